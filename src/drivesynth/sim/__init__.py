"""drivesynth.sim: simulation of H_M and H_m, open or closed loop.

* :mod:`~drivesynth.sim.simulate`: ``simulate(vehicle, scenario, controller=None, *, model=...)``;
* :mod:`~drivesynth.sim.detailed`: H_M on the compiled kernel (:mod:`~drivesynth.sim.kernel`) or on the
  solve_ivp reference path (:mod:`~drivesynth.sim.reference`);
* :mod:`~drivesynth.sim.reduced`: H_m on the solve_ivp event driver;
* :mod:`~drivesynth.sim.protocol`: the controller protocol; :mod:`~drivesynth.sim.controllers`: the
  linear controllers run in compiled code and the per-sample driver of any other;
* :mod:`~drivesynth.sim.initial`, :mod:`~drivesynth.sim.context`, :mod:`~drivesynth.sim.derived`,
  :mod:`~drivesynth.sim.checks`, :mod:`~drivesynth.sim.result`: the initial state, the input schedule and
  counters, the derived signals, the physics checks and the result of a run.
"""
