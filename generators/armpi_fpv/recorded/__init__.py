"""The real ArmPi FPV recordings: the ``armpi_real`` system (:mod:`.real`) and their reader.

``real`` (Config, presets, Generator), ``recordings`` (the vendored folder ``recordings/``, its run lists and
descriptions), ``csvrun`` (one run's six CSV files), ``timestamps`` (every public time format). Importing any of
them imports no MuJoCo: nothing is simulated.
"""
