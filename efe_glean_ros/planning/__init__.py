"""Acting with the trained PV-RNN: error regression, plan generation, EFE, selection.

Part of the agent core: torch and numpy only (never rclpy, never maze_sim).

    efe_terms.py         the named terms of the expected free energy and the selection rules
    error_regression.py  posterior inference over the past window; the carried belief (A, held
                         state) and how it slides
    plan_generation.py   prior rollout, plan generation over past + future, candidate scores,
                         the sync of A
    agent.py             AgentConfig, EfeGleanAgent (efe-glean | habituation | t-glean),
                         load_agent; how world steps map onto model time
"""
