"""A run streamed live over Foxglove's WebSocket protocol (``pbmsim run --live``): the same
Foxglove channels as ``--viz`` writes into a log (particles, springs, walls, mouse springs) and
the per-frame diagnostics, through ``foxglove-sdk``'s server, which Foxglove connects to at
``ws://HOST:PORT``. The server listens on loopback unless another host is given. Frames go out
paced to simulated time (``pace`` times real time) or as fast as the run goes (``pace=None``).
Optional: ``pip install "pbmsim[live]"``."""

from __future__ import annotations

import time

from pbmsim.log.layout import DIAGNOSTICS_SCHEMA, DIAGNOSTICS_SCHEMA_NAME, DIAGNOSTICS_TOPIC, encode, with_time
from pbmsim.run.loop import Sink


class LiveChannels:
    """What the viz channels write to, as a log's JSON channels would be: each a channel of the
    live server, each message stamped with its simulated time [ns]."""

    def __init__(self, foxglove):
        self.foxglove = foxglove
        self.channels: dict = {}

    def add_json_channel(self, topic: str, schema_name: str, schema: bytes) -> None:
        fg = self.foxglove
        self.channels[topic] = fg.Channel(topic, schema=fg.Schema(name=schema_name, encoding="jsonschema", data=schema),
                                          message_encoding="json")

    def write_json(self, topic: str, t: float, data: bytes) -> None:
        self.channels[topic].log(bytes(data), log_time=round(t * 1e9))


class LiveSink(Sink):
    """Streams a run while it goes: start the server, hand it to ``pipeline.execute`` as a sink,
    ``close()`` it when the run ends."""

    def __init__(self, built, *, host: str = "127.0.0.1", port: int = 8765, pace: float | None = 1.0, every: int = 1):
        from pbmsim.optional import load

        foxglove = load("foxglove", what="--live", extra="live")
        from pbmsim.run.viz_sink import VizChannels

        self.server = foxglove.start_server(name=f"pbmsim {built.scene.spec.name}", host=host, port=port)
        self.channels = LiveChannels(foxglove)
        self.viz = VizChannels(self.channels, built, every=every)
        self.channels.add_json_channel(DIAGNOSTICS_TOPIC, DIAGNOSTICS_SCHEMA_NAME, encode(DIAGNOSTICS_SCHEMA))
        self.dim, self.pace, self.started = built.system.space_dim, pace, None

    @property
    def port(self) -> int:
        """The port the server listens on (the one asked for, or the one chosen for port 0)."""
        return self.server.port

    def system(self, t, system):
        self.viz.system(system)

    def frame(self, t, step, y, diagnostics, layout):
        if self.pace is not None:  # frame t goes out at t / pace after the first one
            now = time.perf_counter()
            if self.started is None:
                self.started = now - t / self.pace
            wait = self.started + t / self.pace - now
            if wait > 0:
                time.sleep(wait)
        half = y.size // 2
        self.viz.frame(t, y[:half].reshape(-1, self.dim), y[half:].reshape(-1, self.dim))
        if diagnostics is not None:
            self.channels.write_json(DIAGNOSTICS_TOPIC, t, encode(with_time(t, diagnostics, "diagnostics")))

    def close(self) -> None:
        self.server.stop()
