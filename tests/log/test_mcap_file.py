"""pbmsim's MCAP file writer gives the bytes of the mcap library's Writer for the same calls."""

import io
import random

import pytest
from mcap.writer import CompressionType, Writer

from pbmsim.log.mcap_file import McapFile

LIBRARY = {"lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD, "none": CompressionType.NONE}


def calls(seed: int):
    """A log's worth of calls: header, metadata, an attachment, schemas and channels, messages on
    three channels with times that also go back, flushes, more metadata."""
    rng = random.Random(seed)
    out = [("start", "pbmsim", "pbmsim 1.0"), ("add_metadata", "pbmsim.run", {"a": "1", "b": "two"}),
           ("add_attachment", 0, 0, "scene.yaml", "application/yaml", b"x: 1\n" * 20)]
    for k in range(3):
        out.append(("register_schema", f"s{k}", "jsonschema", b"{}" * (k + 1)))
    for k in range(3):
        out.append(("register_channel", f"/t{k}", "json", k + 1))
    t = 0
    for n in range(rng.randrange(300, 600)):
        t = max(0, t + rng.randrange(-5, 50))
        out.append(("add_message", rng.randrange(1, 4), t, bytes(rng.randrange(256) for _ in range(rng.randrange(0, 90))),
                    t, n))
        if rng.random() < 0.02:
            out.append(("flush",))
        if rng.random() < 0.005:
            out.append(("add_metadata", "note", {"n": str(n)}))
    return out + [("add_metadata", "pbmsim.run_end", {"status": "ok"}), ("finish",)]


def written(writer, stream, script) -> bytes:
    for name, *args in script:
        getattr(writer, name)(*args)
    return stream.getvalue()


@pytest.mark.parametrize("compression", ["lz4", "zstd", "none"])
@pytest.mark.parametrize("chunk_size", [300, 1 << 20])
@pytest.mark.parametrize("seed", [1, 2])
def test_the_file_writer_writes_the_bytes_the_mcap_library_writes(compression, chunk_size, seed):
    script = calls(seed)
    ours, theirs = io.BytesIO(), io.BytesIO()
    library = Writer(theirs, chunk_size=chunk_size, compression=LIBRARY[compression], enable_data_crcs=True)
    assert written(McapFile(ours, chunk_size=chunk_size, compression=compression), ours, script) == \
        written(library, theirs, script)


def test_the_file_writer_names_an_unknown_compression():
    with pytest.raises(ValueError, match="unknown compression 'brotli'"):
        McapFile(io.BytesIO(), compression="brotli")
