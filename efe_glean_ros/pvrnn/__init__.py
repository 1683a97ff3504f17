"""The world model of EFE-GLean: a multi-layer PV-RNN, in PyTorch.

Part of the agent core, so it imports torch and numpy only (never rclpy, never maze_sim):
the same code serves offline training, the ROS agent node and the command line.

    config.py         LayerConfig / HeadConfig / ModelConfig and the paper's presets (Table 1)
    model.py          the PV-RNN module: prior, posterior from caller-held adaptive vectors A,
                      recurrence over a window from held states, prior sampling
    free_energy.py    the terms of the evidence free energy (eq. 6): Gaussian KL, likelihood
    tick_kernel.py    the free energy of a window and its hand-derived gradient, all layers
                      advanced by one matmul per step (the planner's and trainer's hot loop)
    fused.py          that kernel as a differentiable call (training, inspection)
    training.py       full-batch training of weights + per-sequence A, resumable
    checkpoint.py     weights-only checkpoints: save, load, refuse what does not fit
    inspect_model.py  the model check: posterior reconstruction and prior generation
"""
