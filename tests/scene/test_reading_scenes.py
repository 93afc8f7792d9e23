"""Reading a scene: data with positions, YAML 1.2 scalars, hostile input and files refused."""

from __future__ import annotations

import os
import signal
import time
from contextlib import contextmanager

import pytest

import pbmsim
from pbmsim.model.build import build
from pbmsim.errors import SceneError
from pbmsim.limits import DEFAULT_LIMITS
from pbmsim.scene.source_text import read_scene_bytes
from pbmsim.scene.yaml_data import load_text

ONE = ("version: 1\nname: t\ndim: 2\nduration: 1.0\nsolver: {method: rk4, dt: 0.01}\n"
       "output: {interval: 0.1}\nparticles:\n  - {name: a, x: [0, 0]}\n")


@contextmanager
def no_hang(seconds: int = 10):
    """Fail instead of blocking for ever (a bound on a hang, not a timing assertion)."""
    def expired(signum, frame):
        raise AssertionError(f"blocked for more than {seconds} s")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def refused(text: str, **limits) -> str:
    with pytest.raises(SceneError) as caught:
        build(pbmsim.loads(text, file="s.yaml", limits=DEFAULT_LIMITS.replace(**limits)))
    return str(caught.value)


def test_scalars_follow_yaml_1_2_so_no_on_and_1e3_mean_what_they_say():
    doc = load_text("a: 1e3\nb: no\non: 1\nc: .inf\nd: ~\ne: 0x10\nf: '7'\ng: true\n", "s.yaml")
    assert doc.data == {"a": 1000.0, "b": "no", "on": 1, "c": float("inf"), "d": None, "e": 16, "f": "7", "g": True}


def test_every_value_and_key_keeps_its_line_and_column():
    doc = load_text("top:\n  list:\n    - {x: 5}\n", "s.yaml")
    assert str(doc.position(("top", "list", 0, "x"))) == "s.yaml:3:11"
    assert str(doc.position(("top", "list", 0, "x"), key=True)) == "s.yaml:3:8"
    assert str(doc.position(("top", "missing", 4))) == "s.yaml:2:3"  # nearest ancestor


def test_a_billion_laughs_alias_bomb_is_refused_quickly():
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    for i in range(1, 12):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]")
    started = time.perf_counter()
    with pytest.raises(SceneError, match="expands to more than"):
        load_text("\n".join(lines) + "\n", "bomb.yaml")
    assert time.perf_counter() - started < 30  # a hang guard, not a timing


def test_merge_keys_and_complex_keys_are_refused_with_positions():
    with pytest.raises(SceneError) as caught:
        load_text("base: &b {x: 1}\nother:\n  <<: *b\n? [1, 2]\n: 3\n", "m.yaml")
    text = str(caught.value)
    assert "m.yaml:3:3: merge keys '<<' are not supported" in text
    assert "m.yaml:4:3: a mapping key must be a plain name" in text


def test_a_1_gb_file_is_refused_from_its_size_without_reading_it(tmp_path, monkeypatch):
    big = tmp_path / "big.yaml"
    with big.open("wb") as f:
        f.truncate(1 << 30)  # sparse: no disk space used
    monkeypatch.setattr(os, "read", lambda *a: pytest.fail("a file over the limit must not be read"))
    with pytest.raises(SceneError) as caught:
        pbmsim.load(big)
    assert str(caught.value) == (
        f"{big}: the file is 1,073,741,824 bytes; scenes are limited to 4,194,304 bytes: use generators "
        "(chain, grid) instead of long lists, or raise it with --limit file_bytes=N or PBMSIM_MAX_FILE_BYTES=N")


def test_at_most_the_limit_and_one_byte_are_read_whatever_the_size_says(tmp_path, monkeypatch):
    scene = tmp_path / "s.yaml"
    scene.write_text(ONE)  # 133 bytes, but fstat says 0, as files in /proc do
    real_read, real_fstat = os.read, os.fstat
    asked = []
    monkeypatch.setattr(os, "read", lambda fd, n: asked.append(n) or real_read(fd, n))
    monkeypatch.setattr(os, "fstat", lambda fd: _shrunk(real_fstat(fd)))
    with pytest.raises(SceneError, match="the file is more than 100 bytes; scenes are limited to 100 bytes"):
        read_scene_bytes(scene, limits=DEFAULT_LIMITS.replace(file_bytes=100))
    assert sum(asked) == 101


def _shrunk(info):
    """An fstat result that says the file is empty, as /proc files do."""
    fields = list(info)
    fields[6] = 0  # st_size
    return os.stat_result(fields)


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs on this platform")
def test_a_fifo_given_as_the_scene_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "pipe.yaml"
    os.mkfifo(fifo)  # nobody writes to it: a blocking open would wait for ever
    with no_hang(), pytest.raises(SceneError, match="not a regular file"):
        pbmsim.load(fifo)


def test_a_directory_or_a_device_given_as_the_scene_is_refused(tmp_path):
    with pytest.raises(SceneError, match="this is a directory, not a scene file"):
        pbmsim.load(tmp_path)
    if os.path.exists("/dev/zero"):
        with no_hang(), pytest.raises(SceneError, match="not a regular file"):
            pbmsim.load("/dev/zero")


def test_a_scene_given_as_text_is_held_to_the_same_size_limit():
    text = ONE + "# " + "x" * 200 + "\n"
    assert f"the file is {len(text)} characters; scenes are limited to 100 bytes" in refused(text, file_bytes=100)


def test_nodes_are_counted_as_they_are_composed_and_refused_at_the_first_past_the_limit():
    # The mapping, its key, the list, then 97 items make 100 nodes: the 98th item is the 101st.
    text = "a: [" + "0," * 100_000 + "0]\n"
    started = time.perf_counter()
    with pytest.raises(SceneError) as caught:
        load_text(text, "s.yaml", limits=DEFAULT_LIMITS.replace(yaml_nodes=100))
    assert time.perf_counter() - started < 30  # a hang guard: composing all 100,001 items would be one
    assert str(caught.value) == (
        f"s.yaml:1:{5 + 2 * 97}: the document has more than 100 YAML nodes; use generators (chain, grid) "
        "instead of long lists, or raise it with --limit yaml_nodes=N or PBMSIM_MAX_YAML_NODES=N")


def test_mapping_keys_count_as_nodes():
    text = "".join(f"k{i}: 0\n" for i in range(60))  # 1 mapping, 60 keys, 60 values
    load_text(text, "s.yaml", limits=DEFAULT_LIMITS.replace(yaml_nodes=121))
    with pytest.raises(SceneError, match="more than 120 YAML nodes"):
        load_text(text, "s.yaml", limits=DEFAULT_LIMITS.replace(yaml_nodes=120))


def test_nodes_that_aliases_expand_to_count_against_both_node_limits():
    # Written: a mapping with 2 keys, a list of 10, a list of 3 aliases (18 nodes); each alias
    # expands to the 11 nodes of the first list: 48 nodes in all, 33 of them through aliases.
    text = "a: &a [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]\nb: [*a, *a, *a]\n"
    load_text(text, "s.yaml", limits=DEFAULT_LIMITS.replace(yaml_nodes=48, yaml_aliases=33))
    with pytest.raises(SceneError, match=r"more than 47 nodes through aliases; .* --limit yaml_nodes=N"):
        load_text(text, "s.yaml", limits=DEFAULT_LIMITS.replace(yaml_nodes=47))
    with pytest.raises(SceneError, match=r"more than 32 nodes through aliases; .* --limit yaml_aliases=N"):
        load_text(text, "s.yaml", limits=DEFAULT_LIMITS.replace(yaml_aliases=32))


def test_nesting_is_limited_in_the_text_and_through_aliases():
    three = DEFAULT_LIMITS.replace(yaml_depth=3)  # the document's mapping, a list, a number
    load_text("a: [1]\n", "s.yaml", limits=three)
    with pytest.raises(SceneError, match=r"s.yaml:1:6: the YAML is nested more than 3 levels deep here; .*yaml_depth=N"):
        load_text("a: [[1]]\n", "s.yaml", limits=three)
    with pytest.raises(SceneError, match="s.yaml:1:8: the data is nested more than 3 levels deep through aliases"):
        load_text("x: &x [1]\na: [*x]\n", "s.yaml", limits=three)


def test_the_events_limit_is_checked_at_the_first_event_past_it_before_validation():
    events = "events:\n" + "".join(f"  - {{kind: nail, at: 0.{i}, particle: a, bogus: 1}}\n" for i in range(3))
    assert refused(ONE + events, events=2) == (
        "s.yaml:12:5: the scene has 3 events; the limit is 2: merge or remove events, or raise it with "
        "--limit events=N or PBMSIM_MAX_EVENTS=N")


def test_a_scene_keeps_its_limits_for_building():
    chain = ONE + "generators:\n  - {type: chain, name: r, n: 10, start: [0, 0], end: [1, 0]}\n"
    assert "s.yaml:10:31: the chain 'r' makes 10 particles; the limit is 5 per scene" in refused(chain, particles=5)
    assert "s.yaml:10:5: the scene makes 11 particles in all" in refused(chain, particles=10)
    assert "makes 9 springs; the limit is 8 per scene: make 'n' smaller, or raise it with --limit springs=N" in (
        refused(chain, springs=8))
    assert "'output.interval' longer" in refused(ONE, frames=9)
    expression = ONE + "forces:\n  - {type: field, kind: expression, fx: '-x - x'}\n"
    assert "s.yaml:10:42: in 'fx': expression is 6 characters long; the limit is 5" in refused(expression, expression_chars=5)
