"""What every FMU of the project ships, apart from its model: the FMI plumbing.

* ``slave``: the Python slave base (variable table, checks, errors, complete FMU state);
* ``native/fmu_front.c`` and its ``front_*.c``: the native front (its FMI 2.0 face, the state
  machine and fmi2Error; the platform layer; the Python runtime for C hosts; serialized
  states), compiled into ``binaries/linux64/<id>.so`` of every FMU;
* ``packaging``: the generic build (pythonfmu packaging, model-description completion, GUID,
  compilation of the front, validation).

Nothing here knows the plate or the controllers; model code imports this, never the reverse.
"""
