"""The NEUM paper's Sec. VI in simulation: the tables and figures of the closed-loop scenarios.

The scenarios are jobs of the runner (``task: robot``; :mod:`dsbench.scoring.closed_loop` runs
one scenario with a fitted learner on :mod:`dsbench.sim`), so they are seeded, cached and
isolated like every other job; the study ``robot`` (``python -m dsbench study robot``, or its
alias ``python -m dsbench robot``; docs/robot.md) lists them. This layer, above the runner, reads
their results: :mod:`dsbench.robot.tables` (the run and scenario tables) and
:mod:`dsbench.robot.figures` (Figs. 17 and 19), built by the ``robot`` artefact of
:mod:`dsbench.report.artefacts`.
"""
