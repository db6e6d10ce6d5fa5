"""Design pieces shared by the LQR, the MPC and the trajectory optimisation: settings, discretisation, estimation.

* :mod:`~drivesynth.synth.common.settings`: settings files (default path, loading, validation) and the shared
  tables (the tip-out reserve);
* :mod:`~drivesynth.synth.common.discrete`: the zero-order-hold discretisation;
* :mod:`~drivesynth.synth.common.kalman`: H_m's load-augmented estimator model and the steady-state Kalman filter;
* :mod:`~drivesynth.synth.common.reference`: the rigid driveline's shaft-torque reference;
* :mod:`~drivesynth.synth.common.limits`: the engine-torque limits (full-load curve, closed-throttle floor).
"""

__all__: list[str] = []
