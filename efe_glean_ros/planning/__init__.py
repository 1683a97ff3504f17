"""Acting with the trained PV-RNN: error regression, plan generation, EFE, selection.

Part of the agent core: torch and numpy only (never rclpy, never maze_sim).

    efe_terms.py         the named terms of the expected free energy and the selection rules
    error_regression.py  posterior inference over the past window; the carried belief (A, held
                         state) and how it slides
    plan_generation.py   prior rollout, plan generation over past + future, candidate scores,
                         the sync of A
    agent_config.py      AgentConfig: every setting, checked, and its value under the variant;
                         the agent types; the selection rules and the sync, in words
    observation_rows.py  the observation row of a percept (sensed + ĝ); the floor colours
    agent_records.py     StepTerms, AgentSnapshot and the phase clock a step leaves behind
    agent.py             EfeGleanAgent (efe-glean | habituation | t-glean): one step; how world
                         steps map onto model time
    loading.py           load_agent: an agent on a checkpoint (default: the shipped expN.pt)
    planner_settings.py  the user-facing settings, declared once (node, CLI, launch) → AgentConfig
    profiles.py          the paper and realtime profiles; the choices of the settings
    variants.py          the paper, reference and extended variants, in one table
"""
