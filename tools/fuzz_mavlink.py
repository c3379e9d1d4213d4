"""Seeded MAVLink fuzz harness for the vehicle (sim_bridge) and the companion (companion.mavlink).

Two layers, both deterministic for a seed (``random.Random(seed)``):

* **semantic**: correctly framed frames (good CRC, optionally signed) of every
  message type the vehicle and the companion parse -- found by scanning their
  source for message names -- with hostile field values (NaN, inf, 1e38, zero,
  out-of-range enums, extreme integers, random text, our own system id as
  target). The vehicle's and the companion's handlers must not raise (they count
  errors by kind: any count is a finding) and the vehicle's state must stay finite.
* **framing**: byte mutations of those frames (bit flips, random bytes,
  insertions, deletions, truncation, a wrong length byte, unknown flags, a
  swapped magic, splices) followed by a known valid "canary" PING, fed as a TCP-like
  stream (random chunking) and as a UDP datagram. The parser must never raise and
  the canary must always be delivered (resynchronisation from the byte after a bad
  frame's start). In a stream the canary is followed by the stream's continuation
  (valid HEARTBEATs, at least 280 bytes: the longest MAVLink frame), because a
  mutated length byte that claims more bytes than the stream has sent can only be
  found out when they have come (the canary is then delivered late, not lost).

``python -m tools.fuzz_mavlink --cases N --seed S`` prints a report and exits 1 on
any finding; the test suite runs a small bounded case count (tests/integration/test_fuzz.py).
"""
from __future__ import annotations

import argparse
import ast
import asyncio
import math
import random
import struct
import sys
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink2

ROOT = Path(__file__).resolve().parents[1]
#: Modules whose message handling is fuzzed (their string constants name the messages they parse).
PARSER_MODULES = ("sim_bridge/vehicle/vehicle.py", "companion/mavlink/link.py", "companion/mavlink/output_mapping.py",
                  "companion/mavlink/flight.py")
#: the longest MAVLink frame (v2: 10 header + 255 payload + 2 CRC + 13 signature)
MAX_FRAME_BYTES = 280
VEHICLE_SYSID = 1
VEHICLE_COMPID = mavlink2.MAV_COMP_ID_AUTOPILOT1

_INT_RANGE = {"int8_t": (-128, 127), "uint8_t": (0, 255), "int16_t": (-32768, 32767), "uint16_t": (0, 65535),
              "int32_t": (-2**31, 2**31 - 1), "uint32_t": (0, 2**32 - 1), "int64_t": (-2**63, 2**63 - 1),
              "uint64_t": (0, 2**64 - 1)}
_FLOATS = (math.nan, math.inf, -math.inf, 0.0, -0.0, 1e38, -1e38, 3.4e38, 1e-45, 1.0, -1.0)


def parsed_message_types() -> list[str]:
    """MAVLink message names that appear as string constants in :data:`PARSER_MODULES`."""
    known = {cls.msgname: cls for cls in mavlink2.mavlink_map.values()}
    names: set[str] = set()
    for rel in PARSER_MODULES:
        tree = ast.parse((ROOT / rel).read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value in known:
                names.add(node.value)
    return sorted(names)


def _class(name: str):
    for cls in mavlink2.mavlink_map.values():
        if cls.msgname == name:
            return cls
    raise KeyError(name)


def _value(rng: random.Random, ftype: str, fname: str, hostile: bool):
    if fname in ("target_system",):
        return VEHICLE_SYSID if rng.random() < 0.6 else rng.choice((0, 255, rng.randrange(256)))
    if fname in ("target_component",):
        return VEHICLE_COMPID if rng.random() < 0.6 else rng.choice((0, rng.randrange(256)))
    if ftype in ("float", "double"):
        if hostile and rng.random() < 0.3:
            return rng.choice(_FLOATS)
        return rng.uniform(-100.0, 100.0) if rng.random() < 0.8 else rng.uniform(-1e6, 1e6)
    if ftype == "char":
        n = rng.randrange(0, 16)
        return bytes(rng.randrange(1, 256) if hostile else rng.randrange(32, 127) for _ in range(n))
    lo, hi = _INT_RANGE[ftype]
    r = rng.random()
    if hostile and r < 0.25:
        return rng.choice((lo, hi, 0, 1))
    if r < 0.6:
        return rng.randrange(max(lo, 0), min(hi, 400) + 1)      # small ints: enums, command ids, indices
    return rng.randint(lo, hi)


def random_message(rng: random.Random, name: str, hostile: bool = True):
    """A message of type ``name`` with random (possibly hostile) field values."""
    cls = _class(name)
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    args = []
    for fname, ftype in zip(cls.fieldnames, cls.fieldtypes):
        n = lengths.get(fname, 0)
        if ftype == "char":
            v = _value(rng, ftype, fname, hostile)
            args.append(v[:n] if n else v)
        elif n:
            args.append([_value(rng, ftype, fname, hostile) for _ in range(n)])
        else:
            args.append(_value(rng, ftype, fname, hostile))
    if name == "COMMAND_LONG" and rng.random() < 0.7:      # commands the vehicle implements, often
        args[2] = rng.choice((400, 176, 511, 512, 21, 20, 17, 300, 246, 520, 519, 0, 65535))
    return cls(*args)


def encode(rng: random.Random, msg, src=(255, 190), key: bytes | None = None) -> bytes:
    """Frame ``msg`` as MAVLink 2 (signed with ``key`` if given) from system/component ``src``."""
    enc = mavlink2.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    enc.seq = rng.randrange(256)
    if key is not None:
        enc.signing.secret_key = key
        enc.signing.sign_outgoing = True
        from companion.mavlink.transport_frames import signing_timestamp_now
        enc.signing.timestamp = signing_timestamp_now() + rng.randrange(1000)
    try:
        return bytes(msg.pack(enc, force_mavlink1=False))
    except (struct.error, TypeError, ValueError, OverflowError):
        return b""


def mutate(rng: random.Random, frame: bytes, other: bytes) -> bytes:
    """One or a few byte-level mutations of ``frame`` (see the module docstring)."""
    b = bytearray(frame)
    for _ in range(rng.choice((1, 1, 1, 2, 3))):
        if not b:
            b = bytearray(other[:rng.randrange(1, len(other) + 1)])
        op = rng.randrange(10)
        k = rng.randrange(len(b))
        if op == 0:
            b[k] ^= 1 << rng.randrange(8)
        elif op == 1:
            b[k] = rng.randrange(256)
        elif op == 2:
            b[k:k] = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 6)))
        elif op == 3:
            del b[k:k + rng.randrange(1, 6)]
        elif op == 4:
            b = b[:max(1, k)]                              # truncated
        elif op == 5 and len(b) > 1:
            b[1] = rng.randrange(256)                      # wrong payload length
        elif op == 6 and len(b) > 2:
            b[2] = rng.choice((0x02, 0x80, 0xFF, 0x01))    # unknown / signed flags
        elif op == 7:
            b[0] = 0xFE if b[0] == 0xFD else 0xFD          # swapped protocol magic
        elif op == 8:
            b = b[:k] + bytearray(other[rng.randrange(len(other)):])   # splice
        else:
            b += bytes([0xFD]) + bytes(rng.randrange(256) for _ in range(rng.randrange(0, 12)))
    return bytes(b)


@dataclass
class FuzzReport:
    cases: int = 0
    message_types: list[str] = field(default_factory=list)
    semantic_frames: int = 0
    framing_cases: int = 0
    escaped: dict[str, int] = field(default_factory=dict)       # exceptions out of the parser
    canary_lost: int = 0
    canary_examples: list[str] = field(default_factory=list)
    vehicle_handler_errors: int = 0
    vehicle_last_error: str = ""
    companion_errors: dict[str, int] = field(default_factory=dict)
    companion_state_poisoned: int = 0       # a finite telemetry array turned NaN/inf by one frame
    companion_poison_examples: list[str] = field(default_factory=list)
    vehicle_state_finite: bool = True

    @property
    def findings(self) -> int:
        return (sum(self.escaped.values()) + self.canary_lost + self.vehicle_handler_errors
                + sum(self.companion_errors.values()) + self.companion_state_poisoned
                + (0 if self.vehicle_state_finite else 1))

    def lines(self) -> list[str]:
        return [f"cases {self.cases}: {self.semantic_frames} semantic frames of {len(self.message_types)} types, "
                f"{self.framing_cases} framing cases (stream and datagram)",
                f"types: {', '.join(self.message_types)}",
                f"exceptions escaping the parser: {self.escaped or 0}",
                f"canary frames lost after a mutated frame: {self.canary_lost} {self.canary_examples[:3]}",
                f"vehicle handler errors: {self.vehicle_handler_errors} {self.vehicle_last_error}",
                f"companion handler errors: {self.companion_errors or 0}",
                f"companion telemetry poisoned (finite -> NaN/inf): {self.companion_state_poisoned} "
                f"{self.companion_poison_examples[:3]}",
                f"vehicle state finite: {self.vehicle_state_finite}",
                f"findings: {self.findings}"]


def _bare_link(**kw):
    from companion.mavlink.transport import LinkAddress, MavlinkLink
    return MavlinkLink(LinkAddress("tcp", "127.0.0.1", 1), source_system=255, source_component=190, **kw)


def _finite_arrays(obj) -> dict[str, bool]:
    import numpy as np
    return {k: bool(np.all(np.isfinite(v))) for k, v in vars(obj).items()
            if isinstance(v, np.ndarray) and v.dtype.kind == "f"}


def _state_finite(vehicle) -> bool:
    import numpy as np
    st = vehicle.plant.state
    return all(bool(np.all(np.isfinite(np.asarray(getattr(st, n), dtype=float))))
               for n in ("quad_position", "quad_velocity") if hasattr(st, n))


async def _run(cases: int, seed: int) -> FuzzReport:
    from companion.mavlink.link import VehicleLink
    from sim_bridge.vehicle.vehicle import SimVehicle, VehicleConfig

    rng = random.Random(seed)
    rep = FuzzReport(cases=cases, message_types=parsed_message_types())
    vehicle = SimVehicle(config=VehicleConfig(links=("udpin://127.0.0.1:0",), lockstep=True))
    await vehicle.start()
    vlink = vehicle.links[0]
    comp_link = _bare_link(queue_size=0)
    companion = VehicleLink(comp_link)
    comp_link.add_listener(companion.handle)
    hb = mavlink2.MAVLink(None, srcSystem=VEHICLE_SYSID, srcComponent=VEHICLE_COMPID)
    comp_link.feed(bytes(hb.heartbeat_encode(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 0, 0, 0)
                         .pack(hb)))
    canary_enc = mavlink2.MAVLink(None, srcSystem=200, srcComponent=1)
    beat = bytes(canary_enc.heartbeat_encode(6, 8, 0, 0, 0).pack(canary_enc))
    continuation = beat * (MAX_FRAME_BYTES // len(beat) + 1)
    types = rep.message_types
    try:
        for case in range(cases):
            name = types[case % len(types)]
            msg = random_message(rng, name, hostile=rng.random() < 0.7)
            # vehicle-bound frames come from a GCS, companion-bound ones from the vehicle
            frame_v = encode(rng, msg, src=(255, 190))
            frame_c = encode(rng, msg, src=(VEHICLE_SYSID, VEHICLE_COMPID))
            if frame_v:
                rep.semantic_frames += 1
                vlink.feed(frame_v, ("127.0.0.1", 9), datagram=True)
                before = _finite_arrays(companion.telemetry)
                comp_link.feed(frame_c, None, datagram=True)
                after = _finite_arrays(companion.telemetry)
                bad = [k for k, ok in before.items() if ok and not after.get(k, True)]
                if bad:
                    rep.companion_state_poisoned += 1
                    if len(rep.companion_poison_examples) < 5:
                        rep.companion_poison_examples.append(f"{name} -> {bad}")
            if case % 25 == 24:
                await vehicle.advance(vehicle.dt)
            # framing: mutated frame then a canary, as a stream and as a datagram
            base = frame_v or bytes(canary_enc.heartbeat_encode(6, 8, 0, 0, 0).pack(canary_enc))
            other = encode(rng, random_message(rng, rng.choice(types)), src=(255, 190)) or base
            bad = mutate(rng, base, other)
            canary_enc.seq = case % 256
            canary = bytes(canary_enc.ping_encode(10_000_000 + case, case, 0, 0).pack(canary_enc))
            rep.framing_cases += 1
            for datagram in (False, True):
                probe = _bare_link(queue_size=0)
                got = []
                probe.add_listener(lambda m, got=got: got.append(m) if m.get_type() == "PING" else None)
                data = bad + canary + (b"" if datagram else continuation)
                try:
                    if datagram:
                        probe.feed(data, None, datagram=True)
                    else:
                        k = 0
                        while k < len(data):
                            step = rng.randrange(1, 64)
                            probe.feed(data[k:k + step])
                            k += step
                except Exception as exc:   # a finding: the parser must never raise
                    key = type(exc).__name__
                    rep.escaped[key] = rep.escaped.get(key, 0) + 1
                    continue
                if not any(m.time_usec == 10_000_000 + case for m in got):
                    rep.canary_lost += 1
                    if len(rep.canary_examples) < 5:
                        rep.canary_examples.append(f"case {case} {'datagram' if datagram else 'stream'}: "
                                                   f"{bad.hex()[:80]}")
        await vehicle.advance(0.5)
        rep.vehicle_handler_errors = int(vehicle.counters.handler_errors)
        rep.vehicle_last_error = vehicle.last_error if rep.vehicle_handler_errors else ""
        rep.companion_errors = dict(comp_link.stats.errors)
        rep.vehicle_state_finite = _state_finite(vehicle)
    finally:
        await vehicle.stop()
    return rep


def run_fuzz(cases: int = 2000, seed: int = 0) -> FuzzReport:
    """Run the harness (creates its own event loop); returns the report."""
    return asyncio.run(_run(cases, seed))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.fuzz_mavlink", description=__doc__.split("\n\n")[0])
    p.add_argument("--cases", type=int, default=2000, help="number of cases (each: one semantic frame to the "
                   "vehicle and the companion, one mutated frame + canary as stream and datagram)")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    rep = run_fuzz(a.cases, a.seed)
    for line in rep.lines():
        print(line)
    return 1 if rep.findings else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
