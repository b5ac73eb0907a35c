#!/usr/bin/env python3
"""A SEG-Parking graph node in Python: the EV's driver, replaying a recording.

It joins the lock-step graph as the sim's `ego_driver`: for every `{ns}/ego/state` the sim
publishes, it answers `{ns}/ego/cmd` with the command that the recording holds for the
same stamp (the recorded CDR bytes, unchanged). Run with the same episode list as the
recording (the sim's `seed`, `slots`, `task_types`, `episodes_per_cell`), the graph
replays the recorded episodes tick for tick: the same outcomes, ticks and actions.

What it shows: a node outside Rust with only PyPI packages (eclipse-zenoh 1.10.2 for the
transport; mcap and mcap-ros2-support, which decode CDR from the ros2msg schemas the
recording carries) and the protocol every Rust node follows (nodes/node/README.md):
declare subscribers and publishers, then the readiness queryable `{ns}/ready/{role}`,
then the liveliness token `{ns}/alive/{role}`; stop on SIGINT/SIGTERM.

Arguments are those seg-launch passes to every node (`--namespace`, `--zenoh-config`,
`--params`, `--set key=value`, plus `--mode`, `--listen`, `--connect` by hand); params:
`recording` (the MCAP file, required) and `role` (default `replay`). Malformed states are
counted and dropped; a state without a recorded command is counted and left unanswered
(the sim then names the missing command).

    .venv/bin/python examples/python/replay_driver.py --set recording=run/collect.mcap \\
        --connect tcp/127.0.0.1:7447
    seg-launch examples/python/replay.toml --set replay.recording=run/collect.mcap
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
import tomllib

import zenoh
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def parse_value(text: str):
    """A `--set` value: TOML, else the text as a string (the Rust nodes' rule)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def load_params(path: str | None, sets: list[str]) -> dict:
    params = {"recording": "", "role": "replay"}
    if path:
        with open(path, "rb") as f:
            params.update(tomllib.load(f))
    for s in sets:
        key, sep, value = s.partition("=")
        if not sep or not key.strip():
            raise SystemExit(f"replay_driver: bad argument --set {s}: expected key=value")
        params[key.strip()] = parse_value(value.strip())
    unknown = sorted(set(params) - {"recording", "role"})
    if unknown:
        raise SystemExit(f"replay_driver: unknown params {unknown} (known: recording, role)")
    if not params["recording"]:
        raise SystemExit("replay_driver: params: recording (the MCAP file to replay) is not set")
    return params


def read_recording(path: str):
    """(commands by stamp in ns, a decoder for `/ego/state`) from an MCAP recording."""
    factory = DecoderFactory()
    commands: dict[int, bytes] = {}
    state_decoder = None
    try:
        f = open(path, "rb")
    except OSError as e:
        raise SystemExit(f"replay_driver: recording {path}: {e}") from e
    with f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            if channel.topic == "/ego/cmd":
                # log time = the message's sim-time stamp (bag/README.md, "File layout").
                commands[message.log_time] = bytes(message.data)
            elif channel.topic == "/ego/state" and state_decoder is None and schema is not None:
                state_decoder = factory.decoder_for(channel.message_encoding, schema)
    if not commands or state_decoder is None:
        raise SystemExit(f"replay_driver: recording {path} has no /ego/cmd or no /ego/state schema")
    return commands, state_decoder


def zenoh_config(args) -> zenoh.Config:
    if args.zenoh_config:
        config = zenoh.Config.from_file(args.zenoh_config)
    else:
        # The Rust nodes' embedded default (seg_node::embedded_default).
        config = zenoh.Config()
        config.insert_json5("mode", '"peer"')
        config.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]')
        config.insert_json5("scouting/multicast/enabled", "false")
        config.insert_json5("scouting/gossip/enabled", "true")
    if args.mode:
        config.insert_json5("mode", f'"{args.mode}"')
    if args.listen:
        config.insert_json5("listen/endpoints", str(args.listen).replace("'", '"'))
    if args.connect:
        config.insert_json5("connect/endpoints", str(args.connect).replace("'", '"'))
    return config


def log(msg: str) -> None:
    print(f"[replay_driver] {msg}", file=sys.stderr, flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--namespace", default="seg/w0")
    ap.add_argument("--zenoh-config")
    ap.add_argument("--mode", choices=["peer", "client", "router"])
    ap.add_argument("--listen", action="append", default=[])
    ap.add_argument("--connect", action="append", default=[])
    ap.add_argument("--params")
    ap.add_argument("--set", dest="sets", action="append", default=[])
    args = ap.parse_args()
    params = load_params(args.params, args.sets)
    commands, decode_state = read_recording(params["recording"])
    ns, role = args.namespace.rstrip("/"), params["role"]
    log(f"{len(commands)} recorded commands from {params['recording']}; role {role}, namespace {ns}")

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())

    counts = {"states": 0, "published": 0, "missing": 0, "malformed": 0}
    lock = threading.Lock()
    session = zenoh.open(zenoh_config(args))
    cmd_pub = session.declare_publisher(f"{ns}/ego/cmd", congestion_control=zenoh.CongestionControl.BLOCK)

    def on_state(sample: zenoh.Sample) -> None:
        try:
            state = decode_state(sample.payload.to_bytes())
            stamp = state.header.stamp.sec * 1_000_000_000 + state.header.stamp.nanosec
        except Exception:  # noqa: BLE001 - a bad payload is counted, never fatal
            with lock:
                counts["malformed"] += 1
            return
        payload = commands.get(stamp)
        with lock:
            counts["states"] += 1
            if payload is None:
                counts["missing"] += 1
        if payload is None:
            log(f"no recorded command for episode {state.episode} tick {state.tick} (stamp {stamp} ns)")
            return
        cmd_pub.put(payload)
        with lock:
            counts["published"] += 1

    # Subscribers and publishers first, then readiness, then the token (the protocol).
    state_sub = session.declare_subscriber(f"{ns}/ego/state", on_state)
    ready = session.declare_queryable(f"{ns}/ready/{role}", lambda query: query.reply(query.key_expr, b""))
    token = session.liveliness().declare_token(f"{ns}/alive/{role}")
    log(f"announced {ns}/alive/{role}")
    while not stop.wait(0.1):
        pass
    token.undeclare()
    ready.undeclare()
    state_sub.undeclare()
    # Let the last command leave before the session closes.
    time.sleep(0.05)
    session.close()
    log(
        f"{counts['published']} commands published for {counts['states']} states "
        f"({counts['missing']} without a recorded command, {counts['malformed']} malformed)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
