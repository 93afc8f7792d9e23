"""pbmsim run --live: the run's Foxglove channels over Foxglove's WebSocket protocol, on
loopback, paced to simulated time; a WebSocket client subscribes and decodes what it is sent."""

from __future__ import annotations

import json
import struct
import threading
import time

import pytest
from typer.testing import CliRunner

import pbmsim
from pbmsim.cli.app import app
from pbmsim.model.build import build
from pbmsim.run import pipeline

from helpers import scene_text

pytest.importorskip("foxglove")
client = pytest.importorskip("websockets.sync.client")

SWING = scene_text("""
particles:
  - {name: nail, x: [0, 0], fixed: true}
  - {name: bob, x: [1, 0]}
forces:
  - {type: gravity}
  - {type: spring, a: nail, b: bob, ks: 100, kd: 0.1}
""", method="rk4", dt=0.001, duration=1.0, interval=0.05)


def _subscribe(ws, topic: str, sub: int = 7) -> None:
    """Wait for ``topic`` to be advertised and subscribe to it as ``sub``."""
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        message = ws.recv(timeout=5)
        if isinstance(message, str):
            data = json.loads(message)
            ids = {c["topic"]: c["id"] for c in data.get("channels", ())} if data.get("op") == "advertise" else {}
            if topic in ids:
                ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": sub, "channelId": ids[topic]}]}))
                return
    raise AssertionError(f"{topic} was never advertised")


def _messages(ws, sub: int, count: int) -> list[tuple[int, dict]]:
    """(log time [ns], decoded JSON) of the next ``count`` messages of subscription ``sub``."""
    out = []
    while len(out) < count:
        message = ws.recv(timeout=10)
        if isinstance(message, bytes):
            op, got, ns = struct.unpack_from("<BIQ", message)
            if op == 1 and got == sub:
                out.append((ns, json.loads(message[13:])))
    return out


def test_a_client_on_loopback_gets_the_particles_paced_to_simulated_time():
    from pbmsim.run.live_sink import LiveSink

    built = build(pbmsim.loads(SWING))
    settings, _ = pipeline.settings(built)
    live = LiveSink(built, port=0, pace=1.0)
    runner = threading.Thread(target=lambda: pipeline.execute(built, settings, sinks=[live]))
    runner.start()
    try:
        with client.connect(f"ws://127.0.0.1:{live.port}", subprotocols=["foxglove.sdk.v1"], open_timeout=10) as ws:
            _subscribe(ws, "/viz/particles")
            started = time.monotonic()
            got = _messages(ws, 7, 6)
            elapsed = time.monotonic() - started
    finally:
        runner.join(timeout=30)
        live.close()
    times = [ns for ns, _ in got]
    assert times == sorted(times) and all(b - a == 50_000_000 for a, b in zip(times, times[1:]))
    assert got[0][1]["frame_id"] == "world" and got[0][1]["point_stride"] == 12
    assert elapsed >= 0.15  # five frame intervals of 0.05 s of simulated time, at real time


def test_bad_live_options_are_one_line_and_exit_2(tmp_path):
    scene = tmp_path / "swing.yaml"
    scene.write_text(SWING)
    for args, message in ((["--pace", "fast"], "--pace: give a factor of real time above 0"),
                          (["--port", "70000"], "--port: must be a port number from 0 to 65535")):
        result = CliRunner().invoke(app, ["run", str(scene), "-o", str(tmp_path / "s.mcap"), "--live", *args])
        assert result.exit_code == 2 and message in result.output
    assert not list(tmp_path.glob("*.mcap*"))
