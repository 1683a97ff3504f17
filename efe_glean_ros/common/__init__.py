"""Leaf helpers every layer may use: provenance of results (git revision, sha256) and the
statistics of rates and means (Wilson intervals).

    provenance.py  the git revision and file hashes every result records
    stats.py       Wilson intervals, means and deviations
"""
