"""RTT prediction, training and evaluation (Section IV-B).

The predictor the controller runs lives in :mod:`wncs_design.runtime` (``gru_cell``: the paper's
GRU (21)-(25), reset before U_h; ``gru_rollout``: the H-step rollout, numpy and compiled;
``smoother``: Kalman (27)-(29), rounding (30); ``gru``: :class:`GruPredictor`), and its file
schema ``wncs-predictor/2`` in :mod:`wncs_design.formats.predictor`; the AR / Markov / RFC 6298
/ persistence runtime twins in :mod:`wncs_design.runtime.baselines`. Here: ``series`` (what the
controller sees, per tick), ``baselines``, ``evaluate`` (Table 2, Fig. 9a; the horizon's exact /
under / over rates), ``select`` (the per-network choice, ``wncs rtt select``) and ``train``
(PyTorch, optional; the only module that imports torch).
"""
