"""Summarise an .rrd file with the rerun Python SDK (rerun-sdk==0.36.3), as JSON.

    .venv/bin/python nodes/viewer/tests/rrd_summary.py FILE.rrd

Prints {"recordings": [...], "blueprints": N, "entities": {path: {"rows": R,
"static_rows": S, "timelines": [...]}}} for the first recording store; the Rust tests
(nodes/viewer/tests/rrd.rs) check it.
"""

from __future__ import annotations

import json
import sys

import rerun as rr
from rerun.experimental import RrdReader


def main() -> int:
    if len(sys.argv) != 2:
        print("usage: rrd_summary.py FILE.rrd", file=sys.stderr)
        return 2
    reader = RrdReader(sys.argv[1])
    recordings = reader.recordings()
    if not recordings:
        print(f"{sys.argv[1]}: no recording store", file=sys.stderr)
        return 1
    entities: dict[str, dict] = {}
    for chunk in reader.stream(store=recordings[0]):
        e = entities.setdefault(chunk.entity_path.lstrip("/"), {"rows": 0, "static_rows": 0, "timelines": set()})
        if chunk.is_static:
            e["static_rows"] += chunk.num_rows
        else:
            e["rows"] += chunk.num_rows
        e["timelines"].update(chunk.timeline_names)
    out = {
        "sdk_version": rr.__version__,
        "recordings": [{"application_id": r.application_id, "recording_id": r.recording_id} for r in recordings],
        "blueprints": len(reader.blueprints()),
        "entities": {k: {**v, "timelines": sorted(v["timelines"])} for k, v in sorted(entities.items())},
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
