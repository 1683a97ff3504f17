"""The world model of EFE-GLean: a multi-layer PV-RNN, in PyTorch.

Part of the agent core, so it imports torch and numpy only (never rclpy, never maze_sim):
the same code serves offline training, the ROS agent node and the command line.

    config.py         LayerConfig / HeadConfig / ModelConfig and the paper's presets (Table 1)
    model.py          the PV-RNN module: prior, posterior from caller-held adaptive vectors A,
                      recurrence over a window from held states, prior sampling
    free_energy.py    the terms of the evidence free energy (eq. 6): Gaussian KL, likelihood
    tick_kernel.py    the free energy of a window and its hand-derived gradient, all layers
                      advanced by one matmul per step (the planner's and trainer's hot loop)
    tick_layout.py    where each layer sits in the kernel's skewed time and packed features,
                      and the weights packed as the matrices of one tick
    tick_buffers.py   the kernel's working tensors, allocated once, and a forward's pass
    window_likelihood.py  the read-outs' −log p(x | d) against the targets, and its gradient
    native_tick_loops.py  the kernel's tick loops through the C library (`native_kernel`,
                      `native/window_ticks.c`), and the tile plans of its products
    fused.py          the tick kernel as a differentiable call (training, inspection)
    training.py       full-batch training of weights + per-sequence A, resumable; its benchmark
    recommended_settings.py  the settings the shipped models were trained with, per experiment
    train_command.py  `efe-glean train`: its options and defaults
    checkpoint.py     weights-only checkpoints: save, load, refuse what does not fit
    inspect_model.py  the model check: posterior reconstruction and prior generation
    trajectory_patterns.py  a trajectory's decoded colours and pattern, and the patterns' shares
    inspect_command.py  `efe-glean inspect-model`: its options and its human-readable report
"""
