"""drivesynth.models: the hybrid models of the driveline, H_M (detailed) and H_m (reduced).

* :mod:`~drivesynth.models.automaton`: the hybrid-automaton interface the simulator's event driver runs;
* :mod:`~drivesynth.models.detailed`: H_M of Sec. 2, one module per subsystem, compiled with numba
  (the flow, guards and transitions the fast path and the reference path share);
* :mod:`~drivesynth.models.reduced`: H_m of Sec. 4, its parameters, flow, guards and resets.

Models hold no run state: the simulator (:mod:`drivesynth.sim`) owns the buffers of a run.
"""
