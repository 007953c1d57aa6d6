// Foxglove's own WebSocket-protocol client (@foxglove/ws-protocol 0.8) against `wmr foxglove`:
// subscribe to some topics, decode their messages with the schemas the server advertised (protobuf
// from the FileDescriptorSet, JSON as it is) and print one JSON line per decoded message.
//
//   node client.js ws://127.0.0.1:8765 COUNT TIMEOUT_S /sim/pose /sim/path ...
//
// Prints {"op":"advertised",...} for every channel, then {"op":"message","topic":...,"schema":...,
// "message":{...}} until COUNT messages of every asked topic arrived (exit 0) or TIMEOUT_S (exit 3).
// The foxglove-sdk server speaks the `foxglove.sdk.v1` subprotocol and answers HTTP 400 to a client that
// offers only `foxglove.websocket.v1` (what FoxgloveClient's docs say): offer both.
"use strict";

const { FoxgloveClient } = require("@foxglove/ws-protocol");
const WebSocket = require("ws");
const protobuf = require("protobufjs");
const descriptor = require("protobufjs/ext/descriptor");

const [url, countText, timeoutText, ...topics] = process.argv.slice(2);
const wanted = Number(countText);
const timer = setTimeout(() => {
  console.log(JSON.stringify({ op: "timeout", counts: Object.fromEntries(counts) }));
  process.exit(3);
}, Number(timeoutText) * 1000);

const counts = new Map(topics.map((t) => [t, 0]));
const decoders = new Map(); // subscription id -> (bytes -> object)
const channelsBySub = new Map();

function decoderFor(channel) {
  if (channel.encoding === "json") {
    const text = new TextDecoder();
    return (data) => JSON.parse(text.decode(data));
  }
  if (channel.encoding === "protobuf" && channel.schemaEncoding === "protobuf") {
    const bytes = Buffer.from(channel.schema, "base64");
    const set = descriptor.FileDescriptorSet.decode(bytes);
    const root = protobuf.Root.fromDescriptor(set);
    root.resolveAll();
    const type = root.lookupType(channel.schemaName);
    return (data) =>
      type.toObject(type.decode(data), { longs: Number, defaults: true, enums: String });
  }
  throw new Error(`cannot decode ${channel.topic}: ${channel.encoding}/${channel.schemaEncoding}`);
}

const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL, "foxglove.sdk.v1"]);
const client = new FoxgloveClient({ ws });
client.on("error", (err) => {
  console.log(JSON.stringify({ op: "error", error: String(err && err.message ? err.message : err) }));
});
client.on("close", (event) => {
  console.log(JSON.stringify({ op: "close", code: event && event.code }));
  process.exit(4);
});
client.on("serverInfo", (info) => {
  console.log(JSON.stringify({ op: "serverInfo", name: info.name, protocol: ws.protocol }));
});
client.on("advertise", (channels) => {
  for (const channel of channels) {
    console.log(
      JSON.stringify({
        op: "advertised",
        topic: channel.topic,
        encoding: channel.encoding,
        schemaName: channel.schemaName,
        schemaEncoding: channel.schemaEncoding,
      }),
    );
    if (!counts.has(channel.topic)) continue;
    const decode = decoderFor(channel);
    const id = client.subscribe(channel.id);
    decoders.set(id, decode);
    channelsBySub.set(id, channel);
  }
});
client.on("message", ({ subscriptionId, data }) => {
  const channel = channelsBySub.get(subscriptionId);
  const decode = decoders.get(subscriptionId);
  if (!channel || !decode) return;
  const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
  const message = decode(bytes);
  counts.set(channel.topic, counts.get(channel.topic) + 1);
  console.log(
    JSON.stringify({ op: "message", topic: channel.topic, schema: channel.schemaName, message }),
  );
  if ([...counts.values()].every((n) => n >= wanted)) {
    clearTimeout(timer);
    ws.close();
    process.exit(0);
  }
});
