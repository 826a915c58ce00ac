// Foxglove's own WebSocket client (@foxglove/ws-protocol) for tests/test_viewer_foxglove_client.py.
//   node client.js subscribe URL TOPIC[,TOPIC...] COUNT TIMEOUT_S
//     subscribes to the topics, decodes each message with @foxglove/rosmsg2-serialization
//     against the schema the server advertised, prints one JSON line per message, exits after
//     COUNT messages of every topic (or at the timeout, code 2).
//   node client.js count URL TIMEOUT_S
//     subscribes to every channel, decodes nothing, and on SIGINT/SIGTERM (or the timeout)
//     prints the number of messages and bytes received (bench/viewer_overhead.py).
//   node client.js publish URL TOPIC TEXT TIMEOUT_S
//     advertises TOPIC as std_msgs/msg/String (cdr) and sends TEXT every 100 ms until TIMEOUT_S.
// Every line printed is a JSON object: {"event": "serverInfo" | "advertise" | "message" | ...}.
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const { parse } = require("@foxglove/rosmsg");
const { MessageReader, MessageWriter } = require("@foxglove/rosmsg2-serialization");
const WebSocket = require("ws");

const [mode, url, topicArg, countOrText, timeoutArg] = process.argv.slice(2);
const print = (obj) =>
  console.log(JSON.stringify(obj, (k, v) => (typeof v === "bigint" ? Number(v) : v)));
// foxglove-sdk 0.30 speaks foxglove.sdk.v1 and refuses a client offering only the older name.
const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL, "foxglove.sdk.v1"]);
const client = new FoxgloveClient({ ws });
const timeout = setTimeout(() => { print({ event: "timeout" }); process.exit(2); },
  Number(timeoutArg) * 1000);

client.on("error", (error) => { print({ event: "error", error: String(error) }); process.exit(1); });
client.on("serverInfo", (info) => print({ event: "serverInfo", info }));
client.on("status", (status) => print({ event: "status", status }));

if (mode === "subscribe") {
  const wanted = new Set(topicArg.split(","));
  const need = Number(countOrText);
  const counts = new Map();
  const bySubscription = new Map();
  client.on("advertise", (channels) => {
    for (const channel of channels) {
      print({ event: "advertise", id: channel.id, topic: channel.topic, encoding: channel.encoding,
              schemaName: channel.schemaName, schemaEncoding: channel.schemaEncoding });
      if (!wanted.has(channel.topic)) continue;
      // cdr channels decode against their ros2msg schema; json ones are text; others (the
      // protobuf scenes) are reported by size only.
      const reader = channel.encoding === "cdr"
        ? new MessageReader(parse(channel.schema, { ros2: true }))
        : channel.encoding === "json"
          ? { readMessage: (data) => JSON.parse(new TextDecoder().decode(data)) }
          : { readMessage: (data) => ({ byteLength: data.byteLength }) };
      const id = client.subscribe(channel.id);
      bySubscription.set(id, { topic: channel.topic, channel: channel.id, reader });
    }
  });
  // foxglove-sdk 0.30.3 now and then answers a subscription made right after the advertisement
  // (while channels are still being added) with "Unknown channel ID"; subscribe again then.
  client.on("status", ({ message }) => {
    const match = /Unknown channel ID: (\d+)/.exec(message);
    if (!match) return;
    for (const [id, sub] of bySubscription) {
      if (sub.channel !== Number(match[1])) continue;
      bySubscription.delete(id);
      setTimeout(() => {
        print({ event: "resubscribe", channel: sub.channel });
        bySubscription.set(client.subscribe(sub.channel), sub);
      }, 100);
    }
  });
  client.on("unadvertise", (ids) => {
    print({ event: "unadvertise", channels: ids });
    for (const [id, sub] of bySubscription) if (ids.includes(sub.channel)) bySubscription.delete(id);
  });
  client.on("message", ({ subscriptionId, timestamp, data }) => {
    const sub = bySubscription.get(subscriptionId);
    if (!sub) return;
    const decoded = sub.reader.readMessage(data);
    print({ event: "message", topic: sub.topic, timestamp, decoded });
    counts.set(sub.topic, (counts.get(sub.topic) || 0) + 1);
    if ([...wanted].every((t) => (counts.get(t) || 0) >= need)) {
      clearTimeout(timeout);
      client.close();
      process.exit(0);
    }
  });
} else if (mode === "count") {
  const counts = { messages: 0, bytes: 0, channels: 0 };
  const report = () => { print({ event: "counts", ...counts }); process.exit(0); };
  clearTimeout(timeout);
  setTimeout(report, Number(topicArg) * 1000);
  process.on("SIGINT", report);
  process.on("SIGTERM", report);
  client.on("advertise", (channels) => {
    for (const channel of channels) { client.subscribe(channel.id); counts.channels += 1; }
  });
  client.on("message", ({ data }) => { counts.messages += 1; counts.bytes += data.byteLength; });
} else if (mode === "publish") {
  const definition = "string data\n";
  const writer = new MessageWriter(parse(definition, { ros2: true }));
  client.on("serverInfo", () => {
    const id = client.advertise({ topic: topicArg, encoding: "cdr",
                                  schemaName: "std_msgs/msg/String", schema: definition,
                                  schemaEncoding: "ros2msg" });
    setInterval(() => {
      try {
        client.sendMessage(id, writer.writeMessage({ data: countOrText }));
        print({ event: "sent" });
      } catch (error) {
        print({ event: "sendFailed", error: String(error) });
      }
    }, 100);
  });
} else {
  print({ event: "error", error: `unknown mode ${mode}` });
  process.exit(1);
}
