#!/usr/bin/env python3
"""Decodes firmware-bridge frames with cantools and the checked-in DBC, and checks them.

  check_dbc.py vectors VECTORS.jsonl
      every frame the Rust encoder produced (examples/dbc_vectors.rs) decodes to the values the
      Rust side meant; the CRC recomputed here matches.
  check_dbc.py capture CANDUMP.log SENT.txt
      a candump -L capture from the vcan test: every frame decodes, CRCs and versions are
      valid, counters run +1 mod 16 per id, and the capture equals what the sender reported
      sending (SENT.txt: lines "SENT <id hex> <data hex>"), in order.
Exit status 0 only if every check held.
"""
import json
import pathlib
import sys

import cantools

DBC = pathlib.Path(__file__).with_name("fitam_bridge.dbc")
SCALED = {"SpeedLimit_raw": "SpeedLimit", "AppliedLimit_raw": "AppliedLimit"}


def crc8_sae_j1850(data: bytes) -> int:
    crc = 0xFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def frame_crc(can_id: int, data: bytes) -> int:
    return crc8_sae_j1850(can_id.to_bytes(2, "little") + data[:7])


def check_vectors(db, path):
    failures, n = 0, 0
    for line in open(path):
        v = json.loads(line)
        data = bytes.fromhex(v["data"])
        got = db.decode_message(v["id"], data, decode_choices=False, scaling=True)
        n += 1
        if frame_crc(v["id"], data) != data[7]:
            print(f"CRC mismatch in {v}")
            failures += 1
        for name, want in v["signals"].items():
            if name in SCALED:
                sig, want = SCALED[name], want / 100.0
                ok = abs(got[sig] - want) < 1e-9
            else:
                sig = name
                ok = got[sig] == want
            if not ok:
                print(f"id {v['id']:#x} data {v['data']}: {sig} = {got[sig]}, Rust meant {want}")
                failures += 1
    print(f"cantools decoded {n} encoder frames; {failures} mismatch(es)")
    return failures == 0 and n > 0


def parse_candump(path):
    frames = []
    for line in open(path):
        parts = line.split()
        if len(parts) != 3 or "#" not in parts[2]:
            continue
        ident, data = parts[2].split("#", 1)
        frames.append((int(ident, 16), bytes.fromhex(data)))
    return frames


def check_capture(db, dump_path, sent_path):
    bus = parse_candump(dump_path)
    sent = []
    for line in open(sent_path):
        p = line.split()
        if len(p) == 3 and p[0] == "SENT":
            sent.append((int(p[1], 16), bytes.fromhex(p[2])))
    ok = True
    counters, counts, limits = {}, {}, []
    for ident, data in bus:
        msg = db.get_message_by_frame_id(ident)
        s = db.decode_message(ident, data, decode_choices=False)
        counts[msg.name] = counts.get(msg.name, 0) + 1
        if frame_crc(ident, data) != data[7] or s["ProtocolVersion"] != 1:
            print(f"bad CRC or version on the bus: {ident:#x}#{data.hex()}")
            ok = False
        prev = counters.get(ident)
        if prev is not None and s["Counter"] != (prev + 1) % 16:
            print(f"{msg.name}: counter {s['Counter']} after {prev}")
            ok = False
        counters[ident] = s["Counter"]
        if ident == 0x2A0:
            limits.append((round(s["SpeedLimit"], 2), s["LimitSource"]))
    ours = [f for f in bus if f[0] in (0x2A0, 0x2A1)]
    if ours != sent:
        print(f"capture has {len(ours)} sender frames, the sender reported {len(sent)}; they differ")
        for i, (a, b) in enumerate(zip(ours, sent)):
            if a != b:
                print(f"  first difference at {i}: bus {a[0]:#x}#{a[1].hex()} vs sent {b[0]:#x}#{b[1].hex()}")
                break
        ok = False
    sources = {}
    for lim, src in limits:
        sources.setdefault(src, set()).add(lim)
    print(f"candump captured {len(bus)} frames {counts}; equal to the sender's record: {ours == sent}")
    print("speed limits on the bus by source (0 map, 1 stale map, 2 stale pose, 3 startup): "
          + ", ".join(f"{k}: {sorted(v)}" for k, v in sorted(sources.items())))
    if not limits or 0 not in sources or not (sources.keys() & {1, 2}):
        print("expected map-derived limits and watchdog safe-speed frames on the bus")
        ok = False
    return ok


def main():
    db = cantools.database.load_file(str(DBC))
    if len(sys.argv) == 3 and sys.argv[1] == "vectors":
        ok = check_vectors(db, sys.argv[2])
    elif len(sys.argv) == 4 and sys.argv[1] == "capture":
        ok = check_capture(db, sys.argv[2], sys.argv[3])
    else:
        print(__doc__)
        return 2
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
