// Reads an MCAP file with the TypeScript implementation (@mcap/core), CRCs checked, and prints
// JSON: {"messages": {topic: count}, "metadata": [names], "attachments": [names], "profile": str}.
// Used by tests/log/test_writer_and_reader.py to prove pbmsim logs open outside Python.
// Usage: node read_mcap.mjs FILE.mcap
import { open } from "node:fs/promises";
import { McapIndexedReader } from "@mcap/core";
import { decompress } from "fzstd";
import lz4 from "lz4js";

const handle = await open(process.argv[2], "r");
// McapIndexedReader reads through this random-access interface (offsets and sizes are bigint).
const readable = {
  size: async () => BigInt((await handle.stat()).size),
  read: async (offset, size) => {
    const buffer = new Uint8Array(Number(size));
    const { bytesRead } = await handle.read(buffer, 0, buffer.length, Number(offset));
    if (bytesRead !== buffer.length) throw new Error(`short read at ${offset}`);
    return buffer;
  },
};
try {
  const reader = await McapIndexedReader.Initialize({
    readable,
    decompressHandlers: {
      zstd: (data) => decompress(data),
      lz4: (data, size) => lz4.decompress(data, Number(size)),
    },
  });
  const topics = new Map([...reader.channelsById].map(([id, ch]) => [id, ch.topic]));
  const messages = {};
  for await (const message of reader.readMessages({ validateCrcs: true })) {
    const topic = topics.get(message.channelId);
    messages[topic] = (messages[topic] ?? 0) + 1;
  }
  const metadata = [];
  for await (const record of reader.readMetadata()) metadata.push(record.name);
  const attachments = [];
  for await (const record of reader.readAttachments({ validateCrcs: true })) {
    attachments.push(record.name);
  }
  console.log(JSON.stringify({ profile: reader.header.profile, messages, metadata, attachments }));
} finally {
  await handle.close();
}
