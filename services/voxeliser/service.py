"""The voxeliser on the bus: the only file of this service that touches the transport."""

from __future__ import annotations

from prometheus_client import Counter, Histogram

from proto.bus import BusConfig, ServiceRuntime
from proto.voxeliser import (
    SERVICE,
    STRUCTURE_MESH,
    STRUCTURES,
    VOXELISE,
    VoxeliseReply,
    VoxeliseRequest,
)
from services.voxeliser.handlers import handle_structure_mesh, handle_structures, handle_voxelise

CELL_BUCKETS = (10, 100, 1_000, 3_000, 10_000, 30_000, 100_000, 1_000_000)


def build(
    site: str, bus: BusConfig, metrics_port: int | None = 0, metrics_host: str = "127.0.0.1"
) -> ServiceRuntime:
    """The voxeliser's runtime with its three procedures and its own metrics registered."""
    runtime = ServiceRuntime(
        SERVICE, site, bus, metrics_port=metrics_port, metrics_host=metrics_host
    )
    registry = runtime.metrics.registry
    cells = Histogram(
        "lt_voxeliser_cells",
        "Occupied cells per voxelised mesh.",
        buckets=CELL_BUCKETS,
        registry=registry,
    )
    triangles = Counter("lt_voxeliser_triangles", "Triangles voxelised.", registry=registry)
    seconds = Histogram(
        "lt_voxeliser_voxelise_seconds",
        "Time spent rasterising, after loading.",
        registry=registry,
    )

    def voxelise(request: VoxeliseRequest) -> VoxeliseReply:
        reply = handle_voxelise(request)
        cells.observe(reply.n_cells)
        triangles.inc(reply.n_triangles)
        seconds.observe(reply.voxelise_s)
        return reply

    runtime.serve(VOXELISE, voxelise)
    runtime.serve(STRUCTURES, handle_structures)
    runtime.serve(STRUCTURE_MESH, handle_structure_mesh)
    return runtime
