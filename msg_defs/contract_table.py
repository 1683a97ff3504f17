"""The contract as a Markdown table, for the README and for `efe-glean contract`: the
README's topic table is this text, so it cannot drift from the names, types and QoS the
nodes use (a test compares them)."""

from __future__ import annotations

from msg_defs.contract import FRAME_ID, MONITORING, SERVICES, TOPICS, Qos


def qos_words(qos: Qos) -> str:
    """'reliable, transient local, depth 10' and the like."""
    words = ["reliable" if qos.reliable else "best effort"]
    if qos.transient_local:
        words.append("transient local")
    return ", ".join([*words, f"depth {qos.depth}"])


def contract_markdown() -> str:
    """Every topic and service of the contract, one table row each."""
    lines = [f"Frame `{FRAME_ID}`: metres, origin at the lower-left corner of the maze's "
             "bounds (3 × 3 m in the paper's maze, 3 × 4 m in the worlds with a longer stem).",
             "",
             "| topic | type | QoS | units | meaning |", "|---|---|---|---|---|"]
    lines += [f"| `{t.name}` | {t.type_name} | {qos_words(t.qos)} | {t.units} | {t.meaning} |"
              for t in (*TOPICS, *MONITORING)]
    lines += ["", "| service | type | meaning |", "|---|---|---|"]
    lines += [f"| `{s.name}` | {s.type_name} | {s.meaning} |" for s in SERVICES]
    return "\n".join(lines) + "\n"
