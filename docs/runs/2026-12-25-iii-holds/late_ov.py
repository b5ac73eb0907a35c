#!/usr/bin/env python3
"""Where a policy's type iii episodes meet the OV (issue 14, findings rows 95-97).

Reads the episodes.json of `seg-train eval --split id --types iii --shadow --out DIR`
(`shadow_context` with five values per tick: the cars' rear-axle distance, the shadow
expert's status, the EV's speed, the OV's speed, whether the OV has parked) and prints,
for every episode whose OV has not parked when the shadow expert starts braking fully
(its proposal's acceleration <= -0.8 for 1 s while the EV moves), how long the policy's
EV then stood while the OV still drove, and when the OV parked, failures first.

    python3 late_ov.py DIR/episodes.json
"""
import json
import sys


def onset(e):
    sh, c = e["shadow"], e["shadow_context"]
    for t in range(20, len(sh) - 10):
        if all(sh[u][3] <= -0.8 for u in range(t, t + 10)) and c[t][2] > 0.5:
            return t
    return None


def main(path):
    eps = json.load(open(path))
    if not eps or len(eps[0].get("shadow_context", [[0, 0]])[0]) < 5:
        sys.exit(f"{path}: no five-value shadow_context (run seg-train eval --shadow on a build of 2026-12-25 or later)")
    rows = []
    for e in eps:
        c, t = e["shadow_context"], onset(e)
        if t is None:
            continue
        fail = e["result"]["outcome"] != "success"
        hold = run = 0
        for x in c[t:]:
            run = run + 1 if abs(x[2]) < 0.25 and x[4] == 0.0 else 0
            hold = max(hold, run)
        parked = next((u for u, x in enumerate(c) if x[4] == 1.0), None)
        rows.append(
            dict(slot=e["slot"], index=e["index"], outcome=e["result"]["outcome"], fail=fail,
                 ov_driving=c[t][4] == 0.0, ov_speed=c[t][3], gap=c[t][0], ev_stood_s=hold / 10,
                 ov_parks_after_s=None if parked is None else (parked - t) / 10)
        )
    driving = [r for r in rows if r["ov_driving"]]
    print(f"{len(rows)} episodes; the OV still driving at the shadow's brake: {len(driving)} "
          f"({sum(r['fail'] for r in driving)} fail); parked: {len(rows) - len(driving)} "
          f"({sum(r['fail'] for r in rows if not r['ov_driving'])} fail)")
    held = [r for r in driving if r["ev_stood_s"] >= 1.0]
    print(f"the policy stood >= 1 s for a driving OV in {len(held)} of them")
    print("slot index outcome  OV m/s  gap m  EV stood s  OV parks after s")
    for r in sorted(driving, key=lambda r: (not r["fail"], -(r["ov_parks_after_s"] or 1e9)))[:25]:
        p = "never" if r["ov_parks_after_s"] is None else f"{r['ov_parks_after_s']:.1f}"
        print(f"S{r['slot']} {r['index']:5d} {r['outcome']:9s} {r['ov_speed']:6.2f} {r['gap']:6.1f} {r['ev_stood_s']:10.1f} {p:>8s}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "episodes.json")
