"""Figures of recorded runs (the paper's Fig. 6, 8, 9, A2–A5 and the planner's internals).

    run_record.py  a recorded run read back as arrays, and the maze drawn under it
    report.py      `efe-glean report`: the figures of a bag
    paper.py       the paper's figures of one trial
    internals.py   the planner's internals over a trial (candidates, EFE terms, σ²)
"""
