// A Foxglove WebSocket client made of Foxglove's own libraries, no code of onav's: connects to
// onav-view with `@foxglove/ws-protocol`'s FoxgloveClient, subscribes to every advertised
// channel, decodes every message with `@foxglove/rosmsg2-serialization` (the schema parsed by
// `@foxglove/rosmsg`), and when the server closes the connection prints a JSON report on stdout:
// {"channels": {topic: {"schema_name", "schema_encoding", "encoding", "count", "decode_errors",
// "first", "last"}}, "stalled": bool}.
//
// Usage: node view_client.mjs URL [--stall] [--connect-timeout-ms N]
//   It retries connecting until the server listens (bounded), so it can be started before the
//   stack. Prints `SUBSCRIBED <n>` once it subscribed to every advertised channel.
//   --stall   after subscribing, stops reading its socket (a viewer that froze); it prints
//             `STALLED` and keeps the connection open until the server closes it or stdin ends.

// CommonJS packages: their exports through the default import.
import wsProtocol from "@foxglove/ws-protocol";
import rosmsg from "@foxglove/rosmsg";
import rosmsg2 from "@foxglove/rosmsg2-serialization";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;
const { parse } = rosmsg;
const { MessageReader } = rosmsg2;
const SUBPROTOCOL = "foxglove.sdk.v1";

const args = process.argv.slice(2);
const url = args[0];
const stall = args.includes("--stall");
const timeoutArg = args.indexOf("--connect-timeout-ms");
const connectTimeoutMs = timeoutArg >= 0 ? Number(args[timeoutArg + 1]) : 60000;
if (!url) {
  console.error("usage: node view_client.mjs URL [--stall]");
  process.exit(2);
}

const channels = new Map(); // channel id -> {topic, reader, stats}
const bySubscription = new Map(); // subscription id -> channel id
const report = {};
let stalled = false;
let done = false;

function finish(code) {
  if (done) return;
  done = true;
  process.stdout.write(JSON.stringify({ channels: report, stalled }) + "\n", () =>
    process.exit(code),
  );
}

function connect(deadline) {
  // The Foxglove SDK's server speaks the ws-protocol spec under the name `foxglove.sdk.v1`
  // (the library's own constant is its older name, `foxglove.websocket.v1`, which the SDK
  // refuses); the messages are the same, as the client's docs say.
  const ws = new WebSocket(url, [SUBPROTOCOL]);
  let opened = false;
  ws.on("open", () => {
    opened = true;
  });
  ws.on("error", (err) => {
    if (!opened) {
      ws.removeAllListeners();
      if (Date.now() > deadline) {
        console.error(`cannot connect to ${url}: ${err.message}`);
        finish(1);
        return;
      }
      // The server is not listening yet: try again shortly.
      setTimeout(() => connect(deadline), 20);
    }
  });
  ws.on("unexpected-response", () => {});
  const client = new FoxgloveClient({ ws });
  client.on("advertise", (advertised) => {
    for (const ch of advertised) {
      const stats = {
        schema_name: ch.schemaName,
        schema_encoding: ch.schemaEncoding,
        encoding: ch.encoding,
        count: 0,
        decode_errors: 0,
        first: null,
        last: null,
      };
      report[ch.topic] = stats;
      let reader = null;
      try {
        reader = new MessageReader(parse(ch.schema, { ros2: true }));
      } catch (e) {
        stats.schema_error = String(e);
      }
      channels.set(ch.id, { topic: ch.topic, reader, stats });
      const sub = client.subscribe(ch.id);
      bySubscription.set(sub, ch.id);
    }
    process.stdout.write(`SUBSCRIBED ${channels.size}\n`);
    if (stall && !stalled) {
      stalled = true;
      // Stop reading: the kernel's buffers fill and the server's queue for us with them.
      ws._socket.pause();
      process.stdout.write("STALLED\n");
    }
  });
  client.on("message", ({ subscriptionId, data }) => {
    const ch = channels.get(bySubscription.get(subscriptionId));
    if (!ch) return;
    try {
      const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
      const msg = ch.reader.readMessage(bytes);
      const seq = msg.seq ?? msg.transforms?.length ?? null;
      if (ch.stats.first === null) ch.stats.first = typeof seq === "bigint" ? Number(seq) : seq;
      ch.stats.last = typeof seq === "bigint" ? Number(seq) : seq;
      ch.stats.count += 1;
    } catch (e) {
      ch.stats.decode_errors += 1;
    }
  });
  client.on("close", () => {
    if (opened) finish(0);
  });
}

process.stdin.on("end", () => finish(0));
process.stdin.resume();
connect(Date.now() + connectTimeoutMs);
