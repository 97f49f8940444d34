// Streams trial files through Foxglove's own MCAP reader and decoder, the way Foxglove's
// unindexed loader does: @mcap/core's McapStreamReader fed the file piece by piece (append,
// then nextRecord until it has nothing more), each message decoded with
// @foxglove/rosmsg2-serialization from its channel's ros2msg schema (parsed by
// @foxglove/rosmsg), chunks decompressed with @mcap/support's handlers.
//
// usage: node stream_mcap.mjs FILE [--cuts CUTS_FILE] [--piece BYTES]
//
// Without --cuts the whole file is streamed; with it, each length in CUTS_FILE (one a line)
// streams the file's first that many bytes, as a crash or a copy cut there would leave it.
// One JSON line per stream on stdout:
//   {"cut": N, "messages": M, "decoded": D, "topics": {"/tf": n, ...}, "error": null or text,
//    "done": bool (the footer and end magic were read), "first_log_time": "ns" or null,
//    "last_cmd_vel": [linear.x, angular.z] or null}
// A reader that throws is reported in "error" (the stream ends there), never as a crash.

import { readFileSync } from "node:fs";
import { McapStreamReader } from "@mcap/core";
import { loadDecompressHandlers } from "@mcap/support";
import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";

const args = process.argv.slice(2);
const file = args[0];
const opt = (name, fallback) => {
  const i = args.indexOf(name);
  return i >= 0 ? args[i + 1] : fallback;
};
const piece = Number(opt("--piece", "65536"));
const cutsFile = opt("--cuts", null);

const bytes = new Uint8Array(readFileSync(file));
const cuts = cutsFile
  ? readFileSync(cutsFile, "utf8").split(/\s+/).filter(Boolean).map(Number)
  : [bytes.length];
const decompressHandlers = await loadDecompressHandlers();

function stream(cut) {
  const reader = new McapStreamReader({ decompressHandlers, validateCrcs: true });
  const schemas = new Map();
  const channels = new Map();
  const readers = new Map();
  const topics = {};
  let messages = 0;
  let decoded = 0;
  let firstLogTime = null;
  let lastCmdVel = null;
  let error = null;
  try {
    for (let at = 0; at < cut; at += piece) {
      reader.append(bytes.subarray(at, Math.min(cut, at + piece)));
      for (let record; (record = reader.nextRecord()); ) {
        switch (record.type) {
          case "Schema":
            schemas.set(record.id, record);
            break;
          case "Channel":
            channels.set(record.id, record);
            break;
          case "Message": {
            const channel = channels.get(record.channelId);
            messages += 1;
            topics[channel.topic] = (topics[channel.topic] ?? 0) + 1;
            if (firstLogTime === null) firstLogTime = record.logTime.toString();
            let decoder = readers.get(channel.id);
            if (!decoder) {
              const schema = schemas.get(channel.schemaId);
              const text = new TextDecoder().decode(schema.data);
              decoder = new MessageReader(parse(text, { ros2: true }));
              readers.set(channel.id, decoder);
            }
            const msg = decoder.readMessage(record.data);
            decoded += 1;
            if (channel.topic === "/cmd_vel") lastCmdVel = [msg.linear.x, msg.angular.z];
            break;
          }
          default:
            break;
        }
      }
    }
  } catch (e) {
    error = String(e && e.message ? e.message : e);
  }
  return {
    cut,
    messages,
    decoded,
    topics,
    error,
    done: reader.done(),
    first_log_time: firstLogTime,
    last_cmd_vel: lastCmdVel,
  };
}

for (const cut of cuts) {
  process.stdout.write(JSON.stringify(stream(cut)) + "\n");
}
