"""Labels against executed actions in a DAgger collection (launch/collect-dagger.toml).

    .venv/bin/python docs/runs/2026-12-25-dagger/label_stats.py RUN/collect-extra1

RUN/collect-extra1 is the collection's run folder (collect.mcap and the sim's
summary.json). Prints the labelling expert's status counts (0 waiting, 1 planning, 2
tracking, 3 done, 4 failed), its replans per episode, on how many ticks its label and
the executed (policy's) action differ (gear; steering or accel by more than one grid
atom), the same per target slot, and how many of the gear conflicts come while the car
stands or creeps (|v| < 0.25 m/s). Needs the venv of scripts/setup.sh
(mcap-ros2-support).
"""
import collections
import json
import sys
from pathlib import Path

from mcap_ros2.reader import read_ros2_messages


def main(run):
    run = Path(run)
    slot = {e["episode"]: e["slot"] for e in json.loads((run / "summary.json").read_text())["episodes"]}
    cmd, lab, speed = {}, {}, {}
    status = collections.Counter()
    replans = collections.defaultdict(int)
    topics = ["/ego/expert", "/ego/cmd", "/ego/state"]
    for m in read_ros2_messages(str(run / "collect.mcap"), topics=topics):
        r = m.ros_msg
        key = (r.episode, r.tick)
        if m.channel.topic == "/ego/cmd":
            cmd[key] = (r.accel, r.steer, r.gear)
        elif m.channel.topic == "/ego/state":
            speed[key] = r.speed_mps
        else:
            lab[key] = tuple(r.expert_action)
            status[r.status] += 1
            replans[r.episode] = max(replans[r.episode], r.replans)
    if not cmd or set(cmd) != set(lab):
        sys.exit(f"{run}: {len(cmd)} commands, {len(lab)} labels, not one label per executed tick")
    rp = sorted(replans.values())
    print(f"{len(cmd)} ticks of {len(rp)} episodes; expert status counts {dict(sorted(status.items()))}")
    print(f"replans per episode: median {rp[len(rp) // 2]}, max {rp[-1]}")

    def report(name, keys):
        n = len(keys)
        gear = [k for k in keys if cmd[k][2] != lab[k][2]]
        steer = sum(abs(cmd[k][1] - lab[k][1]) > 0.25 for k in keys)
        accel = sum(abs(cmd[k][0] - lab[k][0]) > 0.25 for k in keys)
        slow = sum(abs(speed[k]) < 0.25 for k in gear)
        print(f"{name}: {n} ticks; the label differs in gear on {len(gear)} ({len(gear) / n:.1%}; "
              f"{slow} of them with |v| < 0.25 m/s), steering by > 1 atom on {steer / n:.1%}, "
              f"accel on {accel / n:.1%}")

    report("all", list(cmd))
    for s in sorted(set(slot.values())):
        report(f"S{s}", [k for k in cmd if slot[k[0]] == s])


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
