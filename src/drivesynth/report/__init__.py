"""drivesynth.report: the verification report (:mod:`~drivesynth.report.html`), the regression gate
(:mod:`~drivesynth.report.regress`) and the plots of a simulation or of H_m against H_M.

Nothing is imported here; import the modules themselves.
"""

__all__: list[str] = []
