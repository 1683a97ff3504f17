"""Tables of seeded trials and their statistics: ROS-free.

    run.py            `efe-glean experiment`: a table's worth of trials, resumable, summarised
    worker.py         one trial in a worker process (local pool or Ray)
    ray_executor.py   the same trials on a Ray cluster
    summary.py        summary.json / summary.md of a row
    exp1.py           Exp. 1's first-step analysis (Table 2, Table A1)
    exp1_lookahead.py Exp. 1's model look-ahead over the discrete maze's steps
    timeline.py       per-trial events (when the CS leaves the window, side changes, contacts)
    side_probe.py     does the belief follow the CS? (the teacher drives)
    results_index.py  results/README.md from every row's summary
"""
