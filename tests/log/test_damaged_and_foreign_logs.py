"""Reading damaged and foreign files: a log cut or flipped anywhere, a damaged chunk or scene
attachment, MCAP files of other tools; and interop: the TypeScript MCAP reader opens pbmsim's logs
with every CRC checked."""

import json
import random
import shutil
import subprocess
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from pbmsim.errors import LogError
from pbmsim.log import read_log

from log_writing import INTEROP, RUN, SCENE, assert_frames_are_prefix, write_log


# -- damaged and foreign files -----------------------------------------------------------------


def chunk_ends(path: Path) -> list[tuple[int, int]]:
    """(byte where each chunk record ends, its last log time [ns]) from the summary."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return [(c.chunk_start_offset + c.chunk_length, c.message_end_time) for c in summary.chunk_indexes]


def test_a_log_cut_at_any_offset_reads_as_truncated_with_every_complete_chunk_or_raises_log_error(tmp_path):
    path = write_log(tmp_path / "run.mcap", chunk_size=2048)
    data = path.read_bytes()
    ends = chunk_ends(path)
    assert len(ends) > 5
    rng = random.Random(0)
    offsets = {0, 1, 7, 8, 9, len(data) - 1} | {rng.randrange(len(data)) for _ in range(50)}
    offsets |= {end + d for end, _ in ends for d in (-1, 0, 1)}
    cut = tmp_path / "cut.mcap"
    readable = 0
    for offset in sorted(offsets):
        cut.write_bytes(data[:offset])
        try:
            log = read_log(cut)
        except LogError:
            continue
        readable += 1
        assert log.truncated and log.run == RUN and log.scene_bytes == SCENE
        # Only the open (not yet complete) chunk may be lost.
        last = max((t for end, t in ends if end <= offset), default=-1)
        assert_frames_are_prefix(log, sum(1 for i in range(40) if round(i * 0.01 * 1e9) <= last))
    assert readable > len(offsets) // 2


class _no_other_exception:
    """Lets a read succeed or raise LogError; any other exception fails the test."""

    def __enter__(self):
        return self

    def __exit__(self, kind, value, tb):
        return kind is None or issubclass(kind, LogError)


def test_flipped_bytes_anywhere_give_a_log_error_or_the_unchanged_frames(tmp_path):
    path = write_log(tmp_path / "run.mcap", chunk_size=2048)
    data = path.read_bytes()
    rng = random.Random(1)
    bad = tmp_path / "bad.mcap"
    errors = 0
    for offset in sorted({rng.randrange(len(data)) for _ in range(300)} | set(range(len(data) - 40, len(data)))):
        flipped = bytearray(data)
        flipped[offset] ^= 1 << rng.randrange(8)
        bad.write_bytes(flipped)
        with _no_other_exception():
            read_log(bad, validate_crcs=False)  # unchecked: may read wrong values, never crash
        try:
            log = read_log(bad)
        except LogError:
            errors += 1
            continue
        # A flip the CRCs cannot see may only hit bytes that carry no data (e.g. the final magic).
        assert log.run == RUN and log.scene_bytes == SCENE
        assert_frames_are_prefix(log, 40)
    assert errors > 250


def test_a_flip_inside_chunk_data_is_detected_by_the_crc(tmp_path):
    path = write_log(tmp_path / "run.mcap", chunk_size=2048)
    with open(path, "rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[2]
    data = bytearray(path.read_bytes())
    data[chunk.chunk_start_offset + chunk.chunk_length - 100] ^= 0x10  # inside the compressed data
    path.write_bytes(data)
    with pytest.raises(LogError, match="corrupt"):
        read_log(path)


def test_a_truncated_log_damaged_in_a_chunk_keeps_the_frames_before_the_damage(tmp_path):
    path = write_log(tmp_path / "run.mcap", chunk_size=2048)
    ends = chunk_ends(path)
    data = bytearray(path.read_bytes()[: ends[-2][0]])  # as if killed: no footer, no last chunk
    data[ends[3][0] - 100] ^= 0x01  # inside the fourth chunk's compressed data
    path.write_bytes(data)
    log = read_log(path)
    assert log.truncated and log.status == "truncated"
    assert_frames_are_prefix(log, sum(1 for i in range(40) if round(i * 0.01 * 1e9) <= ends[2][1]))


def test_a_damaged_scene_attachment_is_detected_in_complete_and_truncated_logs(tmp_path):
    path = write_log(tmp_path / "run.mcap")
    data = bytearray(path.read_bytes())
    data[data.index(SCENE) + 5] ^= 0x20  # the attachment's CRC is not checked by the mcap package
    path.write_bytes(data)
    with pytest.raises(LogError, match="CRC mismatch in attachment 'scene.yaml'"):
        read_log(path)
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(LogError, match="before the scene attachment.*CRC mismatch in attachment"):
        read_log(path)


def foreign_mcap(path: Path, *, metadata: bool, topic: str = "/camera", schema: str = "sensor_msgs/msg/Image") -> Path:
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="another tool 1.0")
        if metadata:
            w.add_metadata("pbmsim.run", {"a": "b"})
            w.add_attachment(0, 0, "scene.yaml", "application/yaml", b"")
        channel = w.register_channel(topic, "cdr", w.register_schema(schema, "ros2msg", b"uint8 a"))
        w.add_message(channel, 0, b"\x00\x01\x00\x00\x07", 0)
        w.finish()
    return path


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda p: p.write_bytes(b"PK\x03\x04zip archive"), r"not an MCAP file \(it starts with b'PK\\x03\\x04"),
        (lambda p: p.write_bytes(b""), "empty"),
        (lambda p: p.mkdir(), "is a directory"),
        (lambda p: None, "no such file"),
        (lambda p: foreign_mcap(p, metadata=False), "another tool.*no pbmsim.run metadata"),
        (lambda p: foreign_mcap(p, metadata=True), "another tool: no /pbmsim/state channel"),
        (
            lambda p: foreign_mcap(p, metadata=True, topic="/pbmsim/state"),
            "another tool.*sensor_msgs/msg/Image",
        ),
        (lambda p: p.write_bytes(b"\x89MCAP0\r\n"), "nothing to recover"),
    ],
    ids=["zip", "empty", "directory", "missing", "no-metadata", "no-state-channel", "wrong-schema", "magic-only"],
)
def test_files_that_are_not_pbmsim_logs_give_a_log_error_that_says_why(tmp_path, make, message):
    path = tmp_path / "x.mcap"
    make(path)
    with pytest.raises(LogError, match=message) as info:
        read_log(path)
    assert str(path) in str(info.value)


# -- interop -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def mcap_core():
    """Node's @mcap/core, installed from the lock file on first use (a second MCAP implementation)."""
    if not (shutil.which("node") and shutil.which("npm")):
        pytest.skip("node and npm are not installed")
    if not (INTEROP / "node_modules" / "@mcap" / "core").is_dir():
        install = subprocess.run(
            ["npm", "ci", "--prefix", str(INTEROP), "--no-audit", "--no-fund"],
            capture_output=True,
            text=True,
            timeout=300,
        )
        if install.returncode != 0:
            pytest.skip(f"npm could not install @mcap/core (no registry?): {install.stderr[-500:]}")

    def read(path: Path) -> dict:
        done = subprocess.run(
            ["node", str(INTEROP / "read_mcap.mjs"), str(path)], capture_output=True, text=True, timeout=60
        )
        assert done.returncode == 0, done.stderr
        return json.loads(done.stdout)

    return read


def test_the_typescript_mcap_reader_opens_the_log_with_crc_checks(tmp_path, mcap_core):
    path = write_log(tmp_path / "run.mcap", chunk_size=4096)
    assert mcap_core(path) == {
        "profile": "pbmsim",
        "messages": {"/pbmsim/state": 40, "/pbmsim/diagnostics": 40, "/pbmsim/events": 4},
        "metadata": ["pbmsim.run", "pbmsim.run_end"],
        "attachments": ["scene.yaml"],
    }


GOLDEN_LOGS = sorted((Path(__file__).resolve().parents[2] / "scenes" / "golden").glob("*.mcap"))


@pytest.mark.parametrize("path", GOLDEN_LOGS, ids=[p.stem for p in GOLDEN_LOGS])
def test_every_example_log_opens_in_the_typescript_reader_with_crc_checks(path, mcap_core):
    seen = mcap_core(path)
    log = read_log(path)
    assert seen["messages"]["/pbmsim/state"] == len(log.frames)
    assert seen["messages"].get("/pbmsim/events", 0) == len(log.events)
    assert seen["metadata"] == ["pbmsim.run", "pbmsim.run_end"]
