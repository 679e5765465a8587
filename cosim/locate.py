"""Where a run's FMUs come from: the project's built FMUs (built when missing, and again when
built from other sources), a controller named by its law or by its file, and the labels runs
are known by.

A run's plate may have other modes than the controllers' design model (``truth_plate``: the
N lowest modes, built on first use). One rule for every command (run, compare, frf, export,
sweep, score): a registered law's name is
its label, an FMU file's label is its file stem; a label that is reserved or that another
controller of the same command already has (case-insensitively, as file names are on some
systems) is refused with a message naming both.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from fmu_controller.registry import model_identifiers
from fmu_runtime.standalone import build_standalone

from .build import (
    build_all,
    build_standalone_all,
    built_structure,
    plate_standalone_recipe,
    stale_fmus,
    stale_standalone,
    standalone_folder,
)
from .fmi import model_description
from .master import ConfigurationError
from .system import index_names

OPEN_LOOP = "open-loop"
# Labels name result files (LABEL.csv) and per-law settings (LABEL.NAME=VALUE); these are taken.
RESERVED_LABELS = (OPEN_LOOP, "plate", "ctrl")


def ensure_fmus(fmu_dir: Path, quiet: bool, log: Callable[[str], None] | None = None) -> None:
    """Build every FMU into fmu_dir if one is missing, or all of them again, for the same
    structure, if one was built from other sources than these (``build.stale_fmus``: an edited
    law would otherwise run as it was). A standalone folder (``fmus/standalone``) is built
    from, and with, the Python FMUs of the folder above it.
    """
    needed = ["Plate", *model_identifiers().values()]
    emit = (lambda _m: None) if quiet else (log or print)
    if standalone_folder(fmu_dir):  # built from the Python FMUs of the folder above it
        ensure_fmus(fmu_dir.parent, quiet, log)
        if stale_standalone(fmu_dir):
            if not quiet:
                print(f"building the standalone FMUs into {fmu_dir} ...", file=sys.stderr)
            build_standalone_all(fmu_dir.parent, log=emit)
        return
    if not all((fmu_dir / f"{name}.fmu").exists() for name in needed):
        if not quiet:
            print(f"building the FMUs into {fmu_dir} ...", file=sys.stderr)
        build_all(fmu_dir, log=emit)
        return
    stale = stale_fmus(fmu_dir)
    if stale:
        structure = built_structure(fmu_dir / "Plate.fmu")
        assert structure is not None  # (stale_fmus found none otherwise)
        if not quiet:
            which = "all of them" if len(stale) == len(needed) else \
                ", ".join(p.name for p in stale)
            print(f"rebuilding the FMUs in {fmu_dir}: {which} built from other sources (edited "
                  "code or another version of the project) ...", file=sys.stderr)
        build_all(fmu_dir, modes=structure.modes, n_patches=structure.n_patches, log=emit)


PLATE_FMU = "Plate.fmu"
TRUTH_FOLDER = "truth-plates"
MAX_TRUTH_MODES = 64  # the plate's cost grows as N^4 (its cubic terms): beyond, hours per run


def truth_plate(fmu_dir: Path, n_modes: int | None, quiet: bool) -> Path:
    """The plate FMU a run uses: ``fmu_dir/Plate.fmu`` (``n_modes`` None), or one with the
    ``n_modes`` lowest modes and the patches of ``fmu_dir``'s FMUs (the truth a controller
    designed on fewer modes is judged against), built into ``fmu_dir/truth-plates/`` the
    first time it is asked for, and again after ``fmu_dir``'s FMUs were rebuilt. In a
    standalone folder it is the standalone twin of the Python folder's truth plate.
    """
    default = fmu_dir / PLATE_FMU
    if n_modes is None:
        return default
    if not (isinstance(n_modes, int) and 1 <= n_modes <= MAX_TRUTH_MODES):
        raise ConfigurationError(f"--plate-modes {n_modes!r}: must be an integer in "
                                 f"[1, {MAX_TRUTH_MODES}]")
    if standalone_folder(fmu_dir):  # the standalone twin of the Python folder's truth plate
        python_truth = truth_plate(fmu_dir.parent, n_modes, quiet)
        folder = fmu_dir / TRUTH_FOLDER / python_truth.parent.name
        path = folder / PLATE_FMU
        if not path.exists() or path.stat().st_mtime < python_truth.stat().st_mtime:
            if not quiet:
                print(f"building the standalone plate with {n_modes} modes into {folder} ...",
                      file=sys.stderr)
            build_standalone(plate_standalone_recipe(python_truth), folder)
        return path
    n_patches = len(index_names([v.name for v in model_description(default).modelVariables],
                                "v_act"))
    folder = fmu_dir / TRUTH_FOLDER / f"{n_modes}-modes-{n_patches}-patches"
    path = folder / PLATE_FMU
    # Built again with the folder's FMUs: a truth plate older than Plate.fmu is another build.
    if not path.exists() or path.stat().st_mtime < default.stat().st_mtime:
        if not quiet:
            print(f"building the plate with {n_modes} modes into {folder} ...", file=sys.stderr)
        build_all(folder, modes=n_modes, n_patches=n_patches, laws=[],
                  log=(lambda _m: None) if quiet else print)
    return path


def controller_path(name: str, fmu_dir: Path) -> Path:
    """The FMU of a registered law's short name in fmu_dir, or the given .fmu path."""
    if name.lower() in model_identifiers():
        return fmu_dir / f"{model_identifiers()[name.lower()]}.fmu"
    path = Path(name)
    if path.suffix != ".fmu" or not path.is_file():
        raise ConfigurationError(f"--controller {name!r}: not one of "
                                 f"{list(model_identifiers())} and not an existing .fmu file")
    return path


def controller_label(name: str, path: Path) -> str:
    """The label of a run of controller ``name`` (its FMU ``path``)."""
    return name.lower() if name.lower() in model_identifiers() else path.stem


def run_labels(controllers: Sequence[str], fmu_dir: Path) -> list[tuple[str, Path]]:
    """(label, FMU) per controller, every one checked before anything runs (module rule)."""
    taken: dict[str, str] = {}
    out = []
    for name in controllers:
        path = controller_path(name, fmu_dir)
        label = controller_label(name, path)
        key = label.lower()
        if key in RESERVED_LABELS:
            raise ConfigurationError(f"controller {name!r}: its label {label!r} is reserved "
                                     f"({', '.join(RESERVED_LABELS)}); rename the FMU file")
        if key in taken:
            raise ConfigurationError(f"controllers {taken[key]!r} and {name!r} would both be "
                                     f"labelled {label!r} (labels name the result files and "
                                     "LABEL.NAME settings); rename one FMU file or drop the "
                                     "repeated name")
        taken[key] = name
        out.append((label, path))
    return out


def names_list(option: str, text: str) -> list[str]:
    """The entries of a comma-separated option; empty or repeated entries are refused."""
    return checked_names(option, [item.strip() for item in text.split(",")], text)


def checked_names(option: str, names: Sequence[str], given: object = None) -> list[str]:
    """``names`` (an option's entries: no empty one, none twice), as a list. Entries are kept
    whole, so a path with a comma in it stays one entry when given as a list.
    """
    shown = names if given is None else given
    names = [str(n).strip() for n in names]
    if not any(names) or not all(names):
        raise ConfigurationError(f"{option} {shown!r}: give a comma-separated list without "
                                 "empty entries")
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ConfigurationError(f"{option} {shown!r}: {', '.join(repeated)} is given twice")
    return names
