"""The YAML loader: plain data with positions, YAML 1.2 scalars, hostile input refused."""

from __future__ import annotations

import os
import time

import pytest

from pbmsim.errors import SceneError
from pbmsim.scene.loader import load_text, read_scene_bytes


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
    assert time.perf_counter() - started < 5


def test_merge_keys_and_complex_keys_are_refused_with_positions():
    with pytest.raises(SceneError) as caught:
        load_text("base: &b {x: 1}\nother:\n  <<: *b\n? [1, 2]\n: 3\n", "m.yaml")
    text = str(caught.value)
    assert "m.yaml:3:3: merge keys '<<' are not supported" in text
    assert "m.yaml:4:3: a mapping key must be a plain name" in text


def test_an_oversized_file_is_refused_before_it_is_read(tmp_path):
    big = tmp_path / "big.yaml"
    with big.open("wb") as f:
        f.truncate(17 * 1024 * 1024)
    with pytest.raises(SceneError, match="scenes are limited to"):
        read_scene_bytes(big)


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs on this platform")
def test_a_fifo_given_as_the_scene_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "pipe.yaml"
    os.mkfifo(fifo)
    with pytest.raises(SceneError, match="not a regular file"):
        read_scene_bytes(fifo)
