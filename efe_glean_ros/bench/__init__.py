"""Benchmarks (`efe-glean bench`): speed and memory measured as medians, never asserted in
unit tests.

    bench.py  the verb
    plan.py   planner step time against the control period
    flood.py  memory of the nodes under message floods
"""
