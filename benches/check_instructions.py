#!/usr/bin/env python3
"""CI gate on gungraun instruction counts.

Reads gungraun's output on stdin, compares each benchmark's `Instructions` with
benches/gungraun-baseline.json, and fails when one regresses by more than the tolerance.
`--update` rewrites the baseline from the output instead (after an intended change).
"""
import json
import pathlib
import re
import sys

TOLERANCE = 0.03  # a regression beyond 3 % fails
BASELINE = pathlib.Path(__file__).with_name("gungraun-baseline.json")


def parse(text):
    counts, bench = {}, None
    for line in text.splitlines():
        if line and not line[0].isspace() and "::" in line and not line.startswith("Gungraun"):
            bench = line.split(":(")[0].strip()
        m = re.match(r"\s+Instructions:\s+(\d+)", line)
        if m and bench:
            counts[bench] = int(m.group(1))
    return counts


def main():
    text = sys.stdin.read()
    sys.stdout.write(text)
    counts = parse(text)
    if not counts:
        print("check_instructions: no gungraun results found in the input", file=sys.stderr)
        return 2
    if "--update" in sys.argv:
        BASELINE.write_text(json.dumps(counts, indent=2, sort_keys=True) + "\n")
        print(f"check_instructions: baseline updated with {len(counts)} benchmarks")
        return 0
    baseline = json.loads(BASELINE.read_text())
    failed = False
    for bench, base in sorted(baseline.items()):
        if bench not in counts:
            print(f"FAIL {bench}: missing from this run")
            failed = True
            continue
        now = counts[bench]
        change = (now - base) / base
        verdict = "FAIL" if change > TOLERANCE else "ok"
        failed |= verdict == "FAIL"
        print(f"{verdict:4} {bench}: {now} instructions, baseline {base} ({change:+.2%})")
        if change < -0.10:
            print(f"     {bench} improved by more than 10 %: update the baseline with --update")
    for bench in sorted(set(counts) - set(baseline)):
        print(f"new  {bench}: {counts[bench]} instructions (not in the baseline)")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
