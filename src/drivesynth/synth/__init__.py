"""drivesynth.synth: controller synthesis on H_m (LQR + Kalman, MPC, trajectory optimisation).

* :mod:`~drivesynth.synth.gains`: the gain-file format every design writes and the library reads;
* :mod:`~drivesynth.synth.registry`: the design kinds (designer, settings, controller loader),
  ``load_controller(path, veh=None)`` and ``run_design(kind, ...)``;
* :mod:`~drivesynth.synth.common`: the design pieces the kinds share;
* :mod:`~drivesynth.synth.lqr`, :mod:`~drivesynth.synth.mpc`, :mod:`~drivesynth.synth.trajopt`: the kinds.
"""
