// sead-bridge seen by Foxglove's own client library (`@foxglove/ws-protocol`'s FoxgloveClient, on the `ws`
// package): the implementation Foxglove's tooling builds on, written by neither sead nor its tests.
//
//   node ws_protocol_client.mjs URL DECIMATION SECONDS
//
// Checks: the server's name and the parameters capability; the advertised channels (per-axis telemetry,
// status, bridge status, events) with their schemas; telemetry on /sead/axis0/telemetry at >= 90 % of
// 1000 / DECIMATION per second for SECONDS, each message a JSON object with the schema's fields (F̂'
// included) and cycles that grow; the parameters mode and gains.* read back; a set refused without
// allow_set (an error status, the values unchanged); the raw frames on /sead/can0/frames once subscribed
// (one SYNC per cycle). Prints one line of figures; exits 1 naming the first
// failed check.
import wsProtocol from "@foxglove/ws-protocol";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;

const [url, decimationArg, secondsArg] = process.argv.slice(2);
const decimation = Number(decimationArg);
const seconds = Number(secondsArg);
const fail = (what) => {
  console.log(`FAIL: ${what}`);
  process.exit(1);
};
const check = (ok, what) => ok || fail(what);
setTimeout(() => fail("timed out"), (seconds + 30) * 1000).unref();

// As Lichtblick's WebSocket player offers them: ws-protocol's own name, and the name the foxglove crate's
// server accepts (it refuses a client offering "foxglove.websocket.v1" alone with HTTP 400).
const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL, "foxglove.sdk.v1"]);
const client = new FoxgloveClient({ ws });
const channels = new Map();
const decoder = new TextDecoder();
let serverInfo;
let telemetry;
let statuses = [];
let params;
const received = [];

client.on("error", (e) => fail(`client error: ${e}`));
client.on("serverInfo", (info) => (serverInfo = info));
client.on("status", (s) => statuses.push(s));
client.on("parameterValues", (p) => (params = p));
client.on("advertise", (list) => {
  for (const c of list) {
    channels.set(c.topic, c);
  }
  const t = channels.get("/sead/axis0/telemetry");
  if (t && telemetry === undefined) {
    telemetry = client.subscribe(t.id);
    setTimeout(finish, seconds * 1000);
  }
});
let frames;
const frameMessages = [];
client.on("message", ({ subscriptionId, data }) => {
  if (subscriptionId === telemetry) {
    received.push(JSON.parse(decoder.decode(data)));
  } else if (subscriptionId === frames) {
    frameMessages.push(JSON.parse(decoder.decode(data)));
  }
});

const until = async (cond, what, ms = 5000) => {
  const end = Date.now() + ms;
  while (!cond()) {
    check(Date.now() < end, what);
    await new Promise((r) => setTimeout(r, 20));
  }
};

async function finish() {
  const n = received.length;
  check(serverInfo && serverInfo.name === "sead-bridge", `server name: ${serverInfo && serverInfo.name}`);
  check(serverInfo.capabilities.includes("parameters"), `capabilities: ${serverInfo.capabilities}`);
  for (const [topic, schema] of [
    ["/sead/axis0/telemetry", "sead.Telemetry"],
    ["/sead/status", "sead.Status"],
    ["/sead/bridge", "sead.BridgeStatus"],
    ["/sead/events", "foxglove.Log"],
  ]) {
    const c = channels.get(topic);
    check(c && c.schemaName === schema, `channel ${topic} with schema ${schema}: ${c && c.schemaName}`);
  }
  const t = channels.get("/sead/axis0/telemetry");
  check(t.encoding === "json", `telemetry encoding ${t.encoding}`);
  const fields = Object.keys(JSON.parse(t.schema).properties);
  const want = 1000 / decimation;
  check(n >= 0.9 * want * seconds, `${n} telemetry messages in ${seconds} s, want >= 90 % of ${want}/s`);
  for (const m of received) {
    for (const f of ["cycle", "ref_n", "force_n", "cmd_nm", "d_hat", "alpha_hat", "force_rate_hat", "state", "mode"]) {
      check(f in m, `field ${f} in ${JSON.stringify(m)}`);
      check(fields.includes(f), `the schema names ${f}`);
    }
  }
  check(received.every((m, i) => i === 0 || m.cycle > received[i - 1].cycle), "cycles grow");

  client.getParameters(["mode", "gains.wc"], "get");
  await until(() => params !== undefined, "parameter values");
  const got = Object.fromEntries(params.parameters.map((p) => [p.name, p.value]));
  check(["tracking", "zero-force", "impedance"].includes(got.mode), `mode parameter: ${got.mode}`);
  check(typeof got["gains.wc"] === "number", `gains.wc parameter: ${got["gains.wc"]}`);
  const wc = got["gains.wc"];
  params = undefined;
  const before = statuses.length;
  client.setParameters([{ name: "gains.wc", value: wc + 1 }], "set");
  await until(() => params !== undefined && statuses.length > before, "an answer to the set");
  const after = Object.fromEntries(params.parameters.map((p) => [p.name, p.value]));
  check(after["gains.wc"] === wc, `a read-only bridge keeps gains.wc at ${wc}: ${after["gains.wc"]}`);
  check(statuses.slice(before).some((s) => s.level === 2), "the set is refused with an error status");

  // The raw frames, when asked: subscribed for a second, then unsubscribed.
  const fc = channels.get("/sead/can0/frames");
  check(fc && fc.schemaName === "sead.CanFrame", `frames channel: ${fc && fc.schemaName}`);
  frames = client.subscribe(fc.id);
  await until(() => frameMessages.length > 1000, `frames on /sead/can0/frames: ${frameMessages.length}`, 10000);
  client.unsubscribe(frames);
  const syncs = frameMessages.filter((f) => f.id === 128 && f.dir === "tx").length;
  const cycles = new Set(frameMessages.map((f) => f.cycle)).size;
  check(syncs > 0 && Math.abs(syncs - cycles) <= 2, `one SYNC per cycle: ${syncs} SYNCs, ${cycles} cycles`);
  console.log(
    `@foxglove/ws-protocol FoxgloveClient: ${channels.size} channels, ${n} telemetry messages in ${seconds} s ` +
      `(${(n / seconds).toFixed(1)}/s, want ${want}); mode ${got.mode}, gains.wc ${wc}; read-only set refused; ` +
      `${frameMessages.length} raw frames when subscribed (${syncs} SYNCs in ${cycles} cycles)`
  );
  client.close();
  process.exit(0);
}
