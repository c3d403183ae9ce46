"""The bus runtime and the typed client over real Zenoh sessions on loopback."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor

import pytest
import zenoh

from proto import codec
from proto.bus import BusConfig, ServiceRuntime, live_services, put_commands, session_scope
from proto.client import Client
from proto.errors import CallTimeout, RemoteError, ServiceError, ServiceUnavailable
from proto.messages import Empty, ErrorReply, Message
from proto.procedures import Procedure, info

SITE = "test"


class Echo(Message):
    text: str
    sleep_s: float = 0.0


class EchoBack(Message):
    text: str
    thread: str


class Refused(ServiceError):
    code = "refused"


def _echo(req: Echo) -> EchoBack:
    if req.text == "refuse":
        raise Refused("not this one", field="text")
    if req.text == "crash":
        raise RuntimeError("a bug")
    time.sleep(req.sleep_s)
    return EchoBack(text=req.text.upper(), thread=threading.current_thread().name)


ECHO = Procedure("echoer", "echo", Echo, EchoBack)


@pytest.fixture
def echo_service(router_endpoint: str) -> Iterator[ServiceRuntime]:
    runtime = ServiceRuntime("echoer", SITE, BusConfig(connect=(router_endpoint,)))
    runtime.serve(ECHO, _echo)
    ready = threading.Event()
    thread = threading.Thread(target=runtime.run, kwargs={"ready": ready.set})
    thread.start()
    assert ready.wait(10), "service did not start"
    try:
        yield runtime
    finally:
        runtime.stop()
        thread.join(10)
        assert not thread.is_alive(), "service did not stop"


@pytest.fixture
def client(router_endpoint: str) -> Iterator[Client]:
    with session_scope(BusConfig(connect=(router_endpoint,))) as session:
        yield Client(session, SITE, timeout_s=5.0)


def _count(runtime: ServiceRuntime, outcome: str) -> float:
    value = runtime.metrics.registry.get_sample_value(
        "lt_rpc_requests_total",
        {"service": "echoer", "procedure": "echo", "outcome": outcome},
    )
    return value or 0.0


def test_call_returns_typed_reply(echo_service: ServiceRuntime, client: Client) -> None:
    reply = client.call(ECHO, Echo(text="hi"))
    assert isinstance(reply, EchoBack)
    assert reply.text == "HI"
    assert _count(echo_service, "ok") == 1


def test_json_on_request(echo_service: ServiceRuntime, client: Client) -> None:
    client.wire_format = codec.JSON
    assert client.call(ECHO, Echo(text="json")).text == "JSON"


def test_structured_errors_and_service_survives(
    echo_service: ServiceRuntime, client: Client
) -> None:
    with pytest.raises(RemoteError) as refused:
        client.call(ECHO, Echo(text="refuse"))
    assert refused.value.error.code == "refused"
    assert refused.value.error.field == "text"
    assert refused.value.error.service == "echoer"
    with pytest.raises(RemoteError) as crashed:
        client.call(ECHO, Echo(text="crash"))
    assert crashed.value.error.code == "internal"
    assert client.call(ECHO, Echo(text="still")).text == "STILL"
    assert _count(echo_service, "error") == 2


def test_malformed_payload_gets_structured_error(
    echo_service: ServiceRuntime, client: Client
) -> None:
    key = "lt/test/@v1/echoer/rpc/echo"
    for payload in (b"\xc1garbage", codec.encode(Empty()), b'{"text": 3}'):
        replies = list(client.session.get(key, payload=payload, timeout=5))
        assert len(replies) == 1
        assert replies[0].err is not None
        error = codec.decode(replies[0].err.payload.to_bytes(), ErrorReply)
        assert error.code == "bad_request"
    assert client.call(ECHO, Echo(text="ok")).text == "OK"


def test_absent_service_is_unavailable_at_once(client: Client) -> None:
    t0 = time.perf_counter()
    with pytest.raises(ServiceUnavailable):
        client.call(Procedure("nobody", "echo", Echo, EchoBack), Echo(text="x"), timeout_s=5)
    assert time.perf_counter() - t0 < 1.0


def test_slow_call_times_out(echo_service: ServiceRuntime, client: Client) -> None:
    with pytest.raises(CallTimeout):
        client.call(ECHO, Echo(text="slow", sleep_s=1.5), timeout_s=0.3)


def test_handlers_run_concurrently(echo_service: ServiceRuntime, client: Client) -> None:
    t0 = time.perf_counter()
    with ThreadPoolExecutor(4) as pool:
        replies = list(
            pool.map(lambda i: client.call(ECHO, Echo(text=str(i), sleep_s=0.4)), range(4))
        )
    elapsed = time.perf_counter() - t0
    assert [r.text for r in replies] == ["0", "1", "2", "3"]
    assert len({r.thread for r in replies}) > 1
    assert elapsed < 1.2, f"4 x 0.4 s calls took {elapsed:.2f} s: handlers ran one at a time"


def test_info_and_liveliness(echo_service: ServiceRuntime, client: Client) -> None:
    about = client.call(info("echoer"), Empty())
    assert about.service == "echoer"
    assert about.procedures == ["echo", "info"]
    assert about.metrics_port and about.metrics_port > 0
    assert ("echoer", echo_service.instance) in live_services(client.session, SITE)


def test_commands_published_in_a_burst_all_arrive_in_order(router_endpoint: str) -> None:
    """put_commands blocks where a plain put would drop: a burst of 5,000 robot events to a
    subscriber that stops now and then arrives whole and in order (the twin's 364-event cube
    build once lost 34 of them on a loaded machine)."""
    n = 5_000
    got: list[int] = []
    done = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        got.append(int.from_bytes(sample.payload.to_bytes()[:4], "little"))
        if len(got) % 500 == 0:
            time.sleep(0.05)  # a slow consumer
        if len(got) == n:
            done.set()

    config = BusConfig(connect=(router_endpoint,))
    with session_scope(config) as pub, session_scope(config) as sub_session:
        sub = sub_session.declare_subscriber("lt/t/@v1/twin/evt/robots/*", on_sample)
        try:
            time.sleep(0.5)  # the subscription reaches the router
            payload = bytes(1020)
            put_commands(
                pub,
                (
                    ("lt/t/@v1/twin/evt/robots/0", i.to_bytes(4, "little") + payload)
                    for i in range(n)
                ),
            )
            assert done.wait(30), f"{len(got)} of {n} arrived"
        finally:
            sub.undeclare()
    assert got == list(range(n))
