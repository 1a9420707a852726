"""Robustness and identification studies on the compiled controller against the emulated
machine: the machine unlike the model (a job's [truth]), sweeps over model errors
(:mod:`~lqtrack.study.sweep`), and identification of the hydraulic model from closed-loop data
(:mod:`~lqtrack.study.excitation`, :mod:`~lqtrack.study.identify`)."""
