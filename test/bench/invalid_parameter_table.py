"""Print the invalid-parameter table of issue 5 as markdown: node | parameter | value | refusal message.

Two tables from the same cases (test/test_invalid_parameters.py CASES), on real in-process nodes:
refusals at start-up (parameter_overrides, i.e. -p / --params-file: the node's ValueError; the process
exits 2 with it) and live refusals of set_parameters (SetParametersResult.reason). A case that is not
refused is printed as ACCEPTED and makes the script exit 1.

    .venv/bin/python test/bench/invalid_parameter_table.py
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")  # never leave loopback
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # test/: the cases and ros_helpers

from ros_helpers import ros_context  # noqa: E402
from test_invalid_parameters import CASES, NODES, _overrides, refuse_at_start, refuse_live  # noqa: E402


def _cell(text) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def main() -> int:
    accepted = 0
    with ros_context() as (context, _executor):
        start_rows = []
        for kind, name, value, _reason in CASES:
            message = refuse_at_start(context, kind, name, value)
            accepted += not message
            start_rows.append((kind, name, value, message or "ACCEPTED"))
        nodes = {kind: make(context=context, parameter_overrides=_overrides(kind)) for kind, (make, _, _) in
                 NODES.items()}
        live_rows = []
        for kind, name, value, _reason in CASES:
            ok, message = refuse_live(nodes[kind], name, value)
            accepted += ok
            live_rows.append((kind, name, value, "ACCEPTED" if ok else message))
    for title, rows in (("Refused at start-up (parameter_overrides, -p, --params-file)", start_rows),
                        ("Refused live (set_parameters)", live_rows)):
        print(f"### {title}\n\n| node | parameter | value | refusal message |\n| --- | --- | --- | --- |")
        for kind, name, value, message in rows:
            print(f"| {kind} | `{name}` | `{_cell(repr(value))}` | {_cell(message)} |")
        print()
    print(f"{len(CASES)} cases x 2; not refused: {accepted}")
    return 1 if accepted else 0


if __name__ == "__main__":
    sys.exit(main())
