"""Crafted logs: every one is refused with one LogError (exit 2), quickly and in bounded memory,
never read as a valid log and never a traceback."""

import json
import os
import struct
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from pbmsim.cli import app
from pbmsim.errors import LogError
from pbmsim.log import read_log

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "benchmarks"))

import mcap_model as lm  # noqa: E402  (re-emits logs with valid lengths, indexes and CRCs)


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> Path:
    """A real log with groups, nailed particles, events and created particles, in 6 chunks."""
    folder = tmp_path_factory.mktemp("good")
    path = folder / "one-chunk.mcap"
    result = CliRunner().invoke(app, ["run", str(REPO / "scenes" / "rain_on_springs.yaml"), "-o", str(path), "-q"])
    assert result.exit_code == 0, result.output
    chunked = folder / "good.mcap"
    chunked.write_bytes(lm.emit(lm.split(lm.parse(path.read_bytes()), 6)))
    return chunked


def crafted(good: Path, tmp_path: Path, edit) -> Path:
    model = lm.parse(good.read_bytes())
    edit(model)
    path = tmp_path / "bad.mcap"
    path.write_bytes(lm.emit(model))
    return path


def chunks(model):
    return [r for r in model.data if isinstance(r, lm.Chunk)]


def state_messages(model):
    state = lm.state_channel(model)
    return [r for c in chunks(model) for r in c.records if isinstance(r, lm.Msg) and r.channel == state]


def run_meta(model):
    return next(r for r in model.data if isinstance(r, lm.Meta) and r.name == "pbmsim.run")


def refused(path: Path, match: str) -> str:
    with pytest.raises(LogError, match=match) as info:
        read_log(path)
    message = str(info.value)
    assert "\n" not in message and str(path) in message
    return message


def every_command_refuses(path: Path, good: Path, tmp_path: Path) -> None:
    """replay, diff (both ways), plot and the arrays of pbmsim.read_log: exit 2, one line."""
    import pbmsim

    with pytest.raises(LogError):
        pbmsim.read_log(path)
    runner = CliRunner()
    for args in (["replay", str(path)], ["diff", str(path), str(good)], ["diff", str(good), str(path)],
                 ["plot", str(path), "-o", str(tmp_path / "p.png")]):
        result = runner.invoke(app, args)
        assert result.exit_code == 2, (args, result.output, result.exception)
        assert "Traceback" not in result.output


# -- decompression bombs -----------------------------------------------------------------------


def peak_of_reading(path: Path) -> tuple[str, int]:
    """(the error, peak resident MiB) of read_log in a fresh process. The peak is VmHWM, which
    starts afresh at exec: ru_maxrss would also count the forking test process's own peak."""
    script = (
        "import sys\n"
        "from pbmsim.errors import LogError\n"
        "from pbmsim.log import read_log\n"
        "try:\n    read_log(sys.argv[1]); print('read')\n"
        "except LogError as e:\n    print(e)\n"
        "hwm = next(line for line in open('/proc/self/status') if line.startswith('VmHWM:'))\n"
        "print(int(hwm.split()[1]) // 1024)\n"
    )
    done = subprocess.run([sys.executable, "-c", script, str(path)], capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(REPO)})
    assert done.returncode == 0, done.stderr
    message, peak = done.stdout.strip().rsplit("\n", 1)
    return message, int(peak)


@pytest.mark.parametrize("compression", ["lz4", "zstd"])
def test_a_chunk_declaring_a_gibibyte_is_refused_before_it_is_expanded(good, tmp_path, compression):
    def bomb(model):
        c = chunks(model)[1]
        c.compression, c.payload, c.declared = compression, lm.zeros(compression, 1 << 30), 1 << 30

    message, peak = peak_of_reading(crafted(good, tmp_path, bomb))
    assert "declares 1,073,741,824 bytes of records" in message and "--limit chunk_bytes=N" in message
    assert peak < 300


def test_a_chunk_that_expands_past_what_it_declares_is_refused_within_its_declared_size(good, tmp_path):
    def bomb(model):
        c = chunks(model)[1]
        c.compression, c.payload, c.declared = "lz4", lm.zeros("lz4", 1 << 30), 1000

    message, peak = peak_of_reading(crafted(good, tmp_path, bomb))
    assert "declares 1,000 bytes of records but expands to more" in message
    assert peak < 300


@pytest.mark.parametrize(("tweak", "match"), [
    ("dup", "the summary lists the chunk at byte \\d+ twice"),
    ("many", "the summary lists the chunk at byte \\d+ twice"),
    ("shift", "the summary lists a chunk at byte \\d+ .* that the data section does not hold"),
    ("outside", "outside the data section"),
    ("drop", "the summary does not list the chunk at byte"),
])
def test_duplicated_overlapping_or_outside_chunk_indexes_are_refused(good, tmp_path, tweak, match):
    path = crafted(good, tmp_path, lambda m: setattr(m, "index_tweak", tweak))
    refused(path, match)


def test_a_chunk_repeated_in_the_data_section_is_refused_not_read_twice(good, tmp_path):
    path = crafted(good, tmp_path, lambda m: m.data.insert(m.data.index(chunks(m)[2]), chunks(m)[2]))
    refused(path, "sequence number .* messages are repeated or out of order")


# -- files that are not regular files ----------------------------------------------------------


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_a_fifo_given_as_a_log_is_refused_at_once(tmp_path):
    fifo = tmp_path / "log.mcap"
    os.mkfifo(fifo)
    for command in (["replay", str(fifo)], ["diff", str(fifo), str(fifo)]):
        done = subprocess.run([sys.executable, "-m", "pbmsim", *command], capture_output=True, text=True, timeout=60,
                              env={**os.environ, "PYTHONPATH": str(REPO)})
        assert done.returncode == 2, done.stderr
        assert "is not a regular file (a FIFO, socket or device?)" in done.stderr


def test_a_device_given_as_a_log_is_refused(tmp_path):
    if not Path("/dev/zero").exists():
        pytest.skip("no /dev/zero here")
    refused(Path("/dev/zero"), "is not a regular file")


# -- silent wrong answers ----------------------------------------------------------------------


def test_a_frame_at_t_nan_with_every_later_frame_off_is_refused_and_never_diffs_equal(good, tmp_path):
    def edit(model):
        frames = state_messages(model)
        data = bytearray(frames[3].data)
        data[4:12] = struct.pack("<d", float("nan"))
        frames[3].data = bytes(data)
        for m in frames[4:]:  # every later frame 1 m off in its first coordinate
            data = bytearray(m.data)
            data[28:36] = struct.pack("<d", struct.unpack_from("<d", data, 28)[0] + 1.0)
            m.data = bytes(data)

    path = crafted(good, tmp_path, edit)
    message = refused(path, "/pbmsim/state message 3 .* is malformed")
    assert "nan" in message
    result = CliRunner().invoke(app, ["diff", str(path), str(good)])
    assert result.exit_code == 2 and "equal" not in result.output


@pytest.mark.parametrize("t", [float("inf"), -1.0])
def test_frames_at_non_finite_or_negative_times_are_refused(good, tmp_path, t):
    def edit(model):
        m = state_messages(model)[5]
        m.data = m.data[:4] + struct.pack("<d", t) + m.data[12:]

    refused(crafted(good, tmp_path, edit), "state message 5 .* not a finite number of seconds")


def test_frames_whose_times_do_not_increase_are_refused(good, tmp_path):
    def edit(model):
        frames = state_messages(model)
        frames[6].data = frames[6].data[:4] + frames[5].data[4:12] + frames[6].data[12:]
        frames[6].log_time = frames[5].log_time

    refused(crafted(good, tmp_path, edit), "does not come after the frame before")


def test_a_message_whose_log_time_disagrees_with_the_time_inside_it_is_refused(good, tmp_path):
    def edit(model):
        m = state_messages(model)[-1]
        m.log_time += 1

    refused(crafted(good, tmp_path, edit), "disagrees with its log time")


def test_a_repeated_sequence_number_is_refused(good, tmp_path):
    def edit(model):
        frames = state_messages(model)
        frames[2].seq = frames[1].seq

    refused(crafted(good, tmp_path, edit), "has sequence number 1 after 1")


# -- metadata and events JSON ------------------------------------------------------------------


@pytest.mark.parametrize("key", ["particle_names", "groups", "fixed"])
def test_metadata_json_nested_50000_deep_is_refused_by_every_command(good, tmp_path, key):
    path = crafted(good, tmp_path, lambda m: run_meta(m).entries.update({key: "[" * 50_000 + "]" * 50_000}))
    every_command_refuses(path, good, tmp_path)


@pytest.mark.parametrize(("key", "value"), [
    ("groups", "5"), ("groups", "[1, 2]"), ("groups", '{"net": 3}'), ("groups", '{"net": {"start": -1, "shape": [7]}}'),
    ("groups", '{"net": {"start": 0, "shape": "7"}}'), ("fixed", "[1000]"), ("fixed", '["a"]'), ("fixed", "7"),
    ("particle_names", "[1, 2]"), ("particle_names", '["a", "a"]'), ("dim", "4"),
])
def test_a_particle_table_of_another_shape_than_documented_is_refused_by_every_command(good, tmp_path, key, value):
    path = crafted(good, tmp_path, lambda m: run_meta(m).entries.update({key: value}))
    every_command_refuses(path, good, tmp_path)


@pytest.mark.parametrize("payload", [b"[" * 50_000, b'{"t": NaN, "kind": "x"}', b"[1, 2]", b'{"t": 0.0}'])
def test_events_that_are_not_json_objects_pbmsim_writes_are_refused(good, tmp_path, payload):
    def edit(model):
        events = [r for c in chunks(model) for r in c.records if isinstance(r, lm.Msg) and r.channel not in
                  (lm.state_channel(model),) and b'"kind"' in r.data]
        events[0].data = payload

    refused(crafted(good, tmp_path, edit), "message 0 .* is malformed")


def test_a_layout_event_with_groups_of_another_shape_is_refused(good, tmp_path):
    def edit(model):
        for c in chunks(model):
            for r in c.records:
                if isinstance(r, lm.Msg) and b'"kind":"layout"' in r.data:
                    event = json.loads(r.data)
                    event["groups"] = {"net": [1, 2]}
                    r.data = json.dumps(event, separators=(",", ":")).encode()

    every_command_refuses(crafted(good, tmp_path, edit), good, tmp_path)


# -- other ways a crafted container could break the reader -------------------------------------


def test_two_run_metadata_records_or_two_scene_attachments_are_refused(good, tmp_path):
    refused(crafted(good, tmp_path, lambda m: m.data.insert(2, lm.Meta("pbmsim.run", dict(run_meta(m).entries)))),
            "holds the pbmsim.run metadata twice")
    refused(crafted(good, tmp_path, lambda m: m.data.insert(2, lm.Attach("b.yaml", "application/yaml", b"a: 1\n"))),
            "2 scene attachments")


def test_a_message_on_a_channel_no_record_defines_is_refused(good, tmp_path):
    def edit(model):
        first = chunks(model)[0]
        first.records = [r for r in first.records if isinstance(r, lm.Msg)]
        model.defs = []

    refused(crafted(good, tmp_path, edit), "which no earlier channel record defines")


def test_a_record_inside_a_chunk_that_chunks_may_not_hold_is_refused(good, tmp_path):
    refused(crafted(good, tmp_path, lambda m: chunks(m)[1].records.insert(0, lm.Raw(0, b""))),
            "holds a record of opcode 0x00")


def test_a_metadata_map_with_too_many_entries_is_refused(good, tmp_path):
    path = crafted(good, tmp_path, lambda m: run_meta(m).entries.update({f"k{i}": "" for i in range(20_000)}))
    refused(path, "more than 10,000 entries in one map")


def test_record_lengths_past_the_end_of_the_file_are_refused(good, tmp_path):
    data = bytearray(good.read_bytes())
    starts = [pos for _, _, pos in lm.records(bytes(data), 8, len(data))]
    for at in starts[:4]:
        bad = bytearray(data)
        bad[at + 1 : at + 9] = struct.pack("<Q", 2**63)
        path = tmp_path / "long.mcap"
        path.write_bytes(bad)
        refused(path, "declares 9,223,372,036,854,775,808 bytes")
