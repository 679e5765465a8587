"""What every FMU of the project ships, apart from its model: the FMI plumbing.

* ``slave``: the Python slave base (variable table, checks, errors, complete FMU state);
* ``native/fmu_front.c``: the native front (FMI state machine, fmi2Error, the Python runtime
  for C hosts), compiled into ``binaries/linux64/<id>.so`` of every FMU;
* ``packaging``: the generic build (pythonfmu packaging, model-description completion, GUID,
  compilation of the front, validation).

Nothing here knows the plate or the controllers; model code imports this, never the reverse.
"""
