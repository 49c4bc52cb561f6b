#!/usr/bin/env node
// A fake ArduPilot flight controller built on node-mavlink (ArduPilot's JavaScript MAVLink library),
// used as an independent peer by orthonav's link tests. It serves UDP or TCP (the serial test
// reaches it over TCP through the test's pseudo-terminal relay), streams HEARTBEAT/IMU/attitude/position like an autopilot,
// answers stream requests, sends commands, and records everything orthonav sends. It never judges:
// it writes what it saw to a JSON verdict file and the C++ test asserts on it.
//
// node fake_fc.mjs --transport udp|tcp --duration 8 --out verdict.json
//                  [--drop-at 4 --drop-for 5] [--deny-interval] [--hint-at 2]
import dgram from 'node:dgram'
import fs from 'node:fs'
import net from 'node:net'
import { PassThrough } from 'node:stream'
import { performance } from 'node:perf_hooks'
import {
  MavLinkPacketSplitter, MavLinkPacketParser, MavLinkProtocolV2, minimal, common, ardupilotmega,
} from 'node-mavlink'

const REGISTRY = { ...minimal.REGISTRY, ...common.REGISTRY, ...ardupilotmega.REGISTRY }

function parseArgs(argv) {
  const a = { transport: 'udp', duration: 8, out: 'verdict.json', dropAt: 0, dropFor: 0,
              denyInterval: false, hintAt: 2, port: 0 }
  for (let i = 2; i < argv.length; i++) {
    const k = argv[i]
    const next = () => argv[++i]
    if (k === '--transport') a.transport = next()
    else if (k === '--duration') a.duration = Number(next())
    else if (k === '--out') a.out = next()
    else if (k === '--drop-at') a.dropAt = Number(next())
    else if (k === '--drop-for') a.dropFor = Number(next())
    else if (k === '--deny-interval') a.denyInterval = true
    else if (k === '--hint-at') a.hintAt = Number(next())
    else if (k === '--port') a.port = Number(next())
    else throw new Error(`unknown argument ${k}`)
  }
  return a
}

const args = parseArgs(process.argv)
const SYSID = 1, COMPID = 1
const t0 = performance.now()
const nowS = () => (performance.now() - t0) / 1000
const protocol = new MavLinkProtocolV2(SYSID, COMPID)
let seq = 0

// ---- what we saw ---------------------------------------------------------------------------
const seen = {
  counts: {}, gps_input: [], named_value_float: [], statustext: [], acks: [], heartbeats: [],
  interval_requests: [], data_stream_requests: [], timesync_replies: 0, reserialize_mismatch: 0,
  reserialize_checked: 0, mismatch_examples: [], senders: {}, connections: 0, phases: [],
  invalid_packets: 0, unknown_packets: 0, errors: [],
}
let firstContact = null

// ---- transport -----------------------------------------------------------------------------
let sendRaw = () => {}
let stopTransport = async () => {}
const splitters = []  // one per connection; their CRC-failure counts go into the verdict

function attachStream(readable) {
  const splitter = new MavLinkPacketSplitter()
  splitters.push(splitter)
  const parser = readable.pipe(splitter).pipe(new MavLinkPacketParser())
  parser.on('data', onPacket)
  return splitter
}

function countInvalid() {
  seen.invalid_packets = splitters.reduce((n, s) => n + s.invalidPackages, 0)
  seen.unknown_packets = splitters.reduce((n, s) => n + s.unknownPackagesCount, 0)
}

async function startUdp(port) {
  const sock = dgram.createSocket('udp4')
  const feed = new PassThrough()
  attachStream(feed)
  let remote = null
  sock.on('message', (msg, rinfo) => {
    remote = rinfo
    feed.write(msg)
  })
  await new Promise((res) => sock.bind(port, '127.0.0.1', res))
  sendRaw = (buf) => { if (remote) sock.send(buf, remote.port, remote.address) }
  stopTransport = async () => { countInvalid(); feed.end(); await new Promise((r) => sock.close(r)) }
  seen.connections++
  return sock.address().port
}

async function startTcp(port) {
  const server = net.createServer()
  let client = null
  server.on('connection', (c) => {
    seen.connections++
    client = c
    c.setNoDelay(true)
    attachStream(c)
    c.on('error', () => {})
  })
  await new Promise((res) => server.listen(port, '127.0.0.1', res))
  sendRaw = (buf) => { if (client && !client.destroyed) client.write(buf) }
  stopTransport = async () => {
    countInvalid()
    if (client) client.destroy()
    client = null
    await new Promise((r) => server.close(r))
  }
  return server.address().port
}

async function start(port) {
  if (args.transport === 'udp') return startUdp(port)
  if (args.transport === 'tcp') return startTcp(port)
  throw new Error(`unknown transport ${args.transport}`)
}

function send(msg) {
  const buf = protocol.serialize(msg, seq)
  seq = (seq + 1) & 0xff
  sendRaw(buf)
}

// ---- what orthonav sends -------------------------------------------------------------------
function onPacket(packet) {
  const clazz = REGISTRY[packet.header.msgid]
  if (!clazz) return
  const data = packet.protocol.data(packet.payload, clazz)
  const name = clazz.MSG_NAME
  const t = nowS()
  if (firstContact === null) firstContact = t
  seen.counts[name] = (seen.counts[name] || 0) + 1
  const who = `${packet.header.sysid}/${packet.header.compid}`
  seen.senders[who] = (seen.senders[who] || 0) + 1

  // Byte-identity with an independent encoder: node-mavlink re-serializes what it decoded.
  if (packet.header.magic === 0xfd && !packet.signature) {
    const again = new MavLinkProtocolV2(packet.header.sysid, packet.header.compid).serialize(data, packet.header.seq)
    seen.reserialize_checked++
    if (Buffer.compare(again, packet.buffer) !== 0) {
      seen.reserialize_mismatch++
      if (seen.mismatch_examples.length < 3)
        seen.mismatch_examples.push({ name, got: packet.buffer.toString('hex'), node: again.toString('hex') })
    }
  }

  switch (name) {
    case 'GPS_INPUT':
      seen.gps_input.push({
        t, seq: packet.header.seq, time_usec: data.timeUsec.toString(), gps_id: data.gpsId,
        ignore_flags: data.ignoreFlags, time_week_ms: data.timeWeekMs, time_week: data.timeWeek, fix_type: data.fixType,
        lat: data.lat, lon: data.lon, alt: data.alt, hdop: data.hdop, vdop: data.vdop, vn: data.vn, ve: data.ve,
        vd: data.vd, speed_accuracy: data.speedAccuracy, horiz_accuracy: data.horizAccuracy,
        vert_accuracy: data.vertAccuracy, satellites_visible: data.satellitesVisible, yaw: data.yaw,
        // The peer's own idea of GPS time when it arrived, to check week/ms independently.
        peer_unix_ms: Date.now(),
      })
      break
    case 'NAMED_VALUE_FLOAT':
      seen.named_value_float.push({ t, name: data.name, value: data.value })
      break
    case 'STATUSTEXT':
      seen.statustext.push({ t, severity: data.severity, text: data.text, id: data.id, chunk_seq: data.chunkSeq })
      break
    case 'COMMAND_ACK':
      seen.acks.push({ t, command: data.command, result: data.result, target_system: data.targetSystem,
                       target_component: data.targetComponent })
      break
    case 'HEARTBEAT':
      seen.heartbeats.push({ t, type: data.type, autopilot: data.autopilot, system_status: data.systemStatus,
                             sysid: packet.header.sysid, compid: packet.header.compid,
                             mavlink_version: data.mavlinkVersion })
      break
    case 'TIMESYNC':
      if (data.tc1 !== 0n) seen.timesync_replies++
      break
    case 'COMMAND_LONG': {
      if (data.command === common.MavCmd.SET_MESSAGE_INTERVAL) {
        seen.interval_requests.push({ t, msgid: data._param1, interval_us: data._param2 })
        const ack = new common.CommandAck()
        ack.command = data.command
        ack.result = args.denyInterval ? common.MavResult.UNSUPPORTED : common.MavResult.ACCEPTED
        ack.targetSystem = packet.header.sysid
        ack.targetComponent = packet.header.compid
        send(ack)
      }
      break
    }
    case 'REQUEST_DATA_STREAM':
      seen.data_stream_requests.push({ t, stream: data.reqStreamId, rate: data.reqMessageRate, start: data.startStop })
      break
    default:
      break
  }
}

// ---- what an autopilot sends ---------------------------------------------------------------
const LAT = 46.7, LON = 10.2, ALT_MSL_M = 2000.0
let streaming = true
const bootMs = () => Math.floor(performance.now() - t0) + 60000  // booted a minute before we started

function every(ms, fn) {
  return setInterval(() => { if (streaming) { try { fn() } catch (e) { seen.errors.push(String(e)) } } }, ms)
}

const timers = [
  every(1000, () => {
    const hb = new minimal.Heartbeat()
    hb.type = minimal.MavType.FIXED_WING
    hb.autopilot = minimal.MavAutopilot.ARDUPILOTMEGA
    hb.baseMode = 81
    hb.customMode = 10
    hb.systemStatus = minimal.MavState.ACTIVE
    hb.mavlinkVersion = 3
    send(hb)
  }),
  every(20, () => {
    const m = new common.RawImu()
    m.timeUsec = BigInt(bootMs()) * 1000n
    m.xacc = 0; m.yacc = 0; m.zacc = -1000  // level: specific force -1 g on the FRD z axis (mG)
    m.xgyro = 0; m.ygyro = 0; m.zgyro = 0
    send(m)
  }),
  every(40, () => {
    const m = new common.Attitude()
    m.timeBootMs = bootMs()
    m.roll = 0; m.pitch = 0; m.yaw = 0
    send(m)
  }),
  every(200, () => {
    const m = new common.GlobalPositionInt()
    m.timeBootMs = bootMs()
    m.lat = Math.round(LAT * 1e7); m.lon = Math.round(LON * 1e7)
    m.alt = Math.round(ALT_MSL_M * 1000); m.relativeAlt = 400000
    m.vx = 0; m.vy = 0; m.vz = 0; m.hdg = 0
    send(m)
  }),
  every(500, () => {
    const m = new common.GpsRawInt()
    m.timeUsec = BigInt(Date.now()) * 1000n
    m.fixType = 3; m.lat = Math.round(LAT * 1e7); m.lon = Math.round(LON * 1e7); m.alt = Math.round(ALT_MSL_M * 1000)
    m.eph = 90; m.epv = 150; m.vel = 0; m.cog = 0; m.satellitesVisible = 14
    send(m)
  }),
  every(200, () => {
    const m = new common.VfrHud()
    m.airspeed = 25; m.groundspeed = 25; m.heading = 0; m.throttle = 50; m.alt = ALT_MSL_M; m.climb = 0
    send(m)
  }),
]

function commandLong(command, targetComponent, p5 = 0, p6 = 0) {
  const c = new common.CommandLong()
  c.targetSystem = SYSID
  c.targetComponent = targetComponent
  c.command = command
  c.confirmation = 0
  c._param1 = 0; c._param2 = 0; c._param3 = 0; c._param4 = 0
  c._param5 = p5; c._param6 = p6; c._param7 = 0
  return c
}

const sent = { commands: [] }
function schedule(atS, label, fn) {
  setTimeout(() => { sent.commands.push({ t: nowS(), label }); fn() }, atS * 1000)
}

async function main() {
  const port = await start(args.port)
  console.log(`PORT ${port}`)
  if (args.hintAt > 0) {
    const h = args.hintAt
    schedule(h, 'hint ok', () => send(commandLong(common.MavCmd.USER_1, 191, 46.71, 10.21)))
    schedule(h + 0.3, 'hint bad', () => send(commandLong(common.MavCmd.USER_1, 191, 123.0, 10.21)))
    schedule(h + 0.6, 'unsupported', () => send(commandLong(common.MavCmd.DO_SET_MODE, 191)))
    schedule(h + 0.9, 'other component', () => send(commandLong(common.MavCmd.DO_SET_MODE, 190)))
    schedule(h + 1.2, 'timesync', () => {
      const ts = new common.TimeSync()
      ts.tc1 = 0n
      ts.ts1 = BigInt(Math.round(performance.now() * 1e6))
      send(ts)
    })
  }
  if (args.dropAt > 0) {
    setTimeout(async () => {
      streaming = false
      seen.phases.push({ event: 'drop', t: nowS() })
      await stopTransport()
      setTimeout(async () => {
        await start(port)
        streaming = true
        seen.phases.push({ event: 'restore', t: nowS() })
      }, args.dropFor * 1000)
    }, args.dropAt * 1000)
  }
  setTimeout(async () => {
    streaming = false
    timers.forEach(clearInterval)
    countInvalid()
    const verdict = { args, first_contact_s: firstContact, duration_s: nowS(), sent, ...seen }
    fs.writeFileSync(args.out, JSON.stringify(verdict, (k, v) => (typeof v === 'bigint' ? v.toString() : v), 1))
    await stopTransport().catch(() => {})
    process.exit(0)
  }, args.duration * 1000)
}

main().catch((e) => { console.error(e); process.exit(2) })
