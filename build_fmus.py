"""Build every FMU of the project into fmus/ (see cosim/build.py for what a build does).

Examples
--------
::

    python build_fmus.py                      # the paper's case: 2 lowest modes, 2 patches
    python build_fmus.py --modes 6 --patches 3
    python build_fmus.py --mode-list 1,1 2,1 1,2 --out my_fmus
"""

from cosim.build import main

if __name__ == "__main__":
    raise SystemExit(main())
