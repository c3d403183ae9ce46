"""The bridge's state: every robot's link, the macro table, and what each event becomes.

``on_robot_event`` is what the service's subscriber calls for each ``RobotEvent`` the twin or
the fleet publishes: the robot id is mapped to a robot name (``twin_robot`` of its table), and
for a robot whose link is on (hardware, or dry run) the event becomes a MACRO queued on its
link, or a ``no_macro`` report with its reason. Events of robots whose link is off, or that no
robot table names, are not relayed (they are counted in ``ignored``).

The procedures' handlers live here too, as plain methods: ``link``, ``dry_run``, ``resume``,
``send`` and ``status``. Pure module: no zenoh (events leave through ``on_event``).
"""

from __future__ import annotations

import collections
import threading
import uuid
from collections.abc import Callable

from proto.bridge import (
    N_JOINTS,
    BridgeStatus,
    CmdPacket,
    CommandPacket,
    DryRunRequest,
    JointsPacket,
    LinkRequest,
    LinkStatus,
    MacroCommand,
    MacroPacket,
    MacroTableInfo,
    RobotRequest,
    SendReply,
    SendRequest,
)
from proto.twin import MacrosReply, RobotEvent
from services.bridge.link import EventFn, Link, with_overrides
from services.bridge.macros import MacroTable, NoMacro, Translator
from services.bridge.metrics import BridgeMetrics
from services.bridge.robots import (
    RobotConfig,
    RobotsFileError,
    calibration,
    check_url,
    is_loopback,
)
from services.bridge.settings import QUEUE_LIMIT


class UnknownRobotError(RobotsFileError):
    code = "unknown_robot"


def macro_packet(command: MacroCommand) -> Callable[[int], CommandPacket]:
    def build(seq: int) -> CommandPacket:
        return MacroPacket(
            seq, command.action, command.payload, command.parity, command.entry_split_half
        )

    return build


class Relay:
    """Every robot's link and the translation of events into commands."""

    def __init__(
        self,
        robots: list[RobotConfig],
        metrics: BridgeMetrics,
        on_event: EventFn,
        queue_limit: int = QUEUE_LIMIT,
    ) -> None:
        self.metrics = metrics
        self.on_event = on_event
        self.queue_limit = queue_limit
        self.session_id = uuid.uuid4().hex
        self._configured = {r.name: r for r in robots}
        """The robots file's links: the only non-loopback URLs a link may name."""
        self._links: dict[str, Link] = {}
        self._translators: dict[tuple[str, str], Translator] = {}
        self._lock = threading.Lock()
        self._started = False
        self.table: MacroTable | None = None
        self.ignored: collections.Counter[str] = collections.Counter()
        for config in robots:
            self._links[config.name] = self._new_link(config)

    def _new_link(self, config: RobotConfig) -> Link:
        return Link(config, self.metrics, self.on_event, self.session_id, self.queue_limit)

    # -- lifecycle -------------------------------------------------------------------------------

    def start(self) -> None:
        with self._lock:
            self._started = True
            links = list(self._links.values())
        for link in links:
            link.start()

    def stop(self) -> None:
        with self._lock:
            self._started = False
            links = list(self._links.values())
        for link in links:
            link.stop()

    def set_table(self, reply: MacrosReply, from_cache: bool) -> None:
        self.table = MacroTable(reply, from_cache)

    def links(self) -> dict[str, Link]:
        with self._lock:
            return dict(self._links)

    # -- events from the twin and the fleet ------------------------------------------------------

    def link_for_robot_id(self, robot_id: int) -> Link | None:
        for link in self.links().values():
            if link.config.twin_robot == robot_id:
                return link
        return None

    def on_robot_event(self, source: str, event: RobotEvent) -> None:
        """Relay one event (called in arrival order by one subscriber thread per source)."""
        link = self.link_for_robot_id(event.robot)
        translator = self._translators.setdefault((source, str(event.robot)), Translator())
        command = translator.command(event, self.table)  # always: it tracks the stance
        if link is None or not link.relaying:
            self.ignored[f"{source}/{event.robot}"] += 1
            return
        if isinstance(command, NoMacro):
            link.no_macro(command.action, command.reason, event.time_s)
            return
        link.submit(macro_packet(command), command.action, event.time_s)

    # -- procedures ------------------------------------------------------------------------------

    def _link(self, robot: str) -> Link:
        link = self.links().get(robot)
        if link is None:
            raise UnknownRobotError(f"no robot {robot!r} on this bridge", "robot")
        return link

    def link(self, request: LinkRequest) -> LinkStatus:
        """Create or change a robot's link. A URL must be the robots file's for that robot or
        on loopback: the bridge connects only where the site file says (or to this machine)."""
        if request.url is not None:
            check_url(request.url)
            configured = self._configured.get(request.robot)
            if not is_loopback(request.url) and (
                configured is None or configured.url != request.url
            ):
                raise RobotsFileError(
                    f"{request.url} is not this robot's URL in the robots file, nor loopback",
                    "url",
                )
        zero = (
            None
            if request.calibration_zero_rad is None
            else calibration(request.calibration_zero_rad, "calibration_zero_rad")
        )
        with self._lock:
            existing = self._links.get(request.robot)
            if request.twin_robot is not None:
                taken = [
                    n for n, lk in self._links.items()
                    if lk.config.twin_robot == request.twin_robot and n != request.robot
                ]  # fmt: skip
                if taken:
                    raise RobotsFileError(
                        f"twin robot {request.twin_robot} is {taken[0]}'s", "twin_robot"
                    )
            if existing is None:
                if request.url is None:
                    raise UnknownRobotError(
                        f"no robot {request.robot!r} yet: give its url and token", "url"
                    )
                free = max((lk.config.twin_robot for lk in self._links.values()), default=-1) + 1
                config = RobotConfig(
                    name=request.robot,
                    url=request.url,
                    token=request.token,
                    hardware=bool(request.hardware),
                    dry_run=bool(request.dry_run),
                    twin_robot=free if request.twin_robot is None else request.twin_robot,
                    calibration_zero_rad=zero or (0.0,) * N_JOINTS,
                )
            else:
                config = with_overrides(
                    existing.config, url=request.url, token=request.token,
                    hardware=request.hardware, dry_run=request.dry_run,
                    twin_robot=request.twin_robot, calibration_zero_rad=zero,
                )  # fmt: skip
            if config.hardware and config.token is None:
                raise RobotsFileError("a link that is on needs the robot's token", "token")
            if existing is None:
                link = self._links[request.robot] = self._new_link(config)
                if self._started:
                    link.start()
            else:
                link = existing
                link.reconfigure(config)
        return link.status()

    def dry_run(self, request: DryRunRequest) -> LinkStatus:
        link = self._link(request.robot)
        link.reconfigure(with_overrides(link.config, dry_run=request.on))
        return link.status()

    def resume(self, request: RobotRequest) -> LinkStatus:
        link = self._link(request.robot)
        link.resume()
        return link.status()

    def send(self, request: SendRequest) -> SendReply:
        """One command by hand, through the robot's queue."""
        link = self._link(request.robot)
        given = [v is not None for v in (request.macro, request.joint_angles_rad, request.cmd)]
        if sum(given) != 1:
            raise RobotsFileError("give one of macro, joint_angles_rad or cmd", "macro")
        if not link.relaying:
            raise RobotsFileError(f"{request.robot}'s link is off (link it first)", "robot")
        if request.macro is not None:
            macro = request.macro
            if self.table is None or self.table.get(macro) is None:
                reason = (
                    "no macro table yet" if self.table is None else self.table.why_missing(macro)
                )
                link.no_macro(macro.action, reason)
                return SendReply(robot=request.robot, seq=None, outcome="no_macro", reason=reason)
            return link.submit(macro_packet(macro), macro.action)
        if request.joint_angles_rad is not None:
            robot_rad = [
                q + z for q, z in zip(request.joint_angles_rad, link.config.calibration_zero_rad,
                                      strict=True)
            ]  # fmt: skip
            move_s = request.move_time_s

            def joints(seq: int) -> CommandPacket:
                q = robot_rad
                return JointsPacket(seq, (q[0], q[1], q[2], q[3], q[4]), move_s)

            return link.submit(joints, "joints")
        text = request.cmd or ""
        return link.submit(lambda seq: CmdPacket(seq, text), f"cmd:{text[:32]}")

    def status(self) -> BridgeStatus:
        table = self.table
        info = MacroTableInfo(
            loaded=table is not None,
            model_hash="" if table is None else table.reply.model_hash,
            library_key="" if table is None else table.reply.library_key,
            macros=0 if table is None else len(table),
            actions=0 if table is None else len(table.reply.actions),
            missing=[] if table is None else table.missing_names(),
            from_cache=False if table is None else table.from_cache,
        )
        return BridgeStatus(
            robots=[lk.status() for _, lk in sorted(self.links().items())], macro_table=info
        )
