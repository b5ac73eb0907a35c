"""Labels against executed actions in a DAgger recording (launch/collect-dagger.toml).

    .venv/bin/python docs/runs/2026-12-25-dagger/label_stats.py RUN/collect-extra1/collect.mcap

Prints the labelling expert's status counts (0 waiting, 1 planning, 2 tracking, 3 done,
4 failed), its replans per episode, and on how many ticks its label and the executed
(policy's) action differ: in gear, by more than one grid atom in steering or in accel.
Needs the venv of scripts/setup.sh (mcap-ros2-support).
"""
import collections
import sys

from mcap_ros2.reader import read_ros2_messages


def main(path):
    cmd, lab = {}, {}
    status = collections.Counter()
    replans = collections.defaultdict(int)
    for m in read_ros2_messages(path, topics=["/ego/expert", "/ego/cmd"]):
        r = m.ros_msg
        key = (r.episode, r.tick)
        if m.channel.topic == "/ego/cmd":
            cmd[key] = (r.accel, r.steer, r.gear)
        else:
            lab[key] = tuple(r.expert_action)
            status[r.status] += 1
            replans[r.episode] = max(replans[r.episode], r.replans)
    n = len(cmd)
    if n == 0 or set(cmd) != set(lab):
        sys.exit(f"{path}: {n} commands, {len(lab)} labels, not one label per executed tick")
    gear = sum(cmd[k][2] != lab[k][2] for k in cmd)
    steer = sum(abs(cmd[k][1] - lab[k][1]) > 0.25 for k in cmd)
    accel = sum(abs(cmd[k][0] - lab[k][0]) > 0.25 for k in cmd)
    rp = sorted(replans.values())
    print(f"{n} ticks of {len(rp)} episodes; expert status counts {dict(sorted(status.items()))}")
    print(f"replans per episode: median {rp[len(rp) // 2]}, max {rp[-1]}")
    print(f"label differs from the executed action: gear {gear / n:.1%}, steer > 1 atom {steer / n:.1%}, "
          f"accel > 1 atom {accel / n:.1%}")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
