"""Models' native per-step kernels, loaded with ctypes; nothing here knows a model.

A model declares its kernel once, as a ``ModelKernel``: the C header its structures are
declared in, and the library it is compiled into. ``pip install`` compiles each kernel
(``setup.py``, an optional extension) into ``<package>/_<name>*.so``; inside an FMU it is part
of the FMU's native binary (``packaging.compile_front``), which the slave names with
``prefer_library``. ``ModelKernel.library()`` is None when there is no kernel (no C compiler at
install: one warning line, then the model's numpy reference runs) or when
``SMARTPLATE_KERNEL=numpy`` selects the numpy reference.

The ctypes structures are read from the headers themselves (``structure``), so the C
declarations are the only ones; the loader still compares the structures' sizes and the
header's digest with what the library was compiled from, so a stale build is refused instead
of read wrongly. ``Bound`` keeps the numpy arrays a structure points to alive and contiguous.
"""

from __future__ import annotations

import ctypes
import hashlib
import importlib.machinery
import logging
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

ENV_SELECT = "SMARTPLATE_KERNEL"
"""Set to ``numpy`` to run the numpy reference instead of the native kernels."""
ENV_LIBRARY = "SMARTPLATE_KERNEL_LIBRARY"
"""Path of a shared library that exports the kernels (an FMU's own binary)."""

_log = logging.getLogger(__name__)
_preferred: list[Path] = []

# The C types a kernel header's structures use (plain declarations: ``type a, *b;``).
_C_TYPES: dict[str, Any] = {"int": ctypes.c_int, "long": ctypes.c_long,
                            "double": ctypes.c_double}


def header_fields(text: str, name: str) -> list[tuple[str, Any]]:
    """The ctypes fields of ``typedef struct {...} <name>;`` in a C header's ``text``, in
    order. A header's structures are plain: ``int``, ``long`` or ``double`` fields, pointers
    to them, and pointers to other structures (as ``void *``); anything else is refused.
    """
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    bodies = {struct: body for body, struct in
              re.findall(r"typedef struct \{([^{}]*)\}\s*(\w+);", text)}
    if name not in bodies:
        raise ValueError(f"no 'typedef struct {{...}} {name};' in the header (it has "
                         f"{sorted(bodies)})")
    fields: list[tuple[str, Any]] = []
    for declaration in bodies[name].split(";"):
        declaration = " ".join(declaration.split())
        if not declaration:
            continue
        match = re.fullmatch(r"(?:const )?(\w+)\s*(.*)", declaration)
        if match is None:
            raise ValueError(f"{name}: cannot read the declaration {declaration!r}")
        base, declarators = match.groups()
        for declarator in declarators.split(","):
            parts = re.fullmatch(r"\s*(\**)\s*(\w+)\s*", declarator)
            if parts is None:  # (an array, a bit field, a function pointer, ...)
                raise ValueError(f"{name}: cannot read the declarator {declarator.strip()!r} "
                                 f"of {declaration!r}")
            stars, field = parts.groups()
            if base not in _C_TYPES and stars != "*":
                raise ValueError(f"{name}.{field}: type {base}{' ' + stars if stars else ''} "
                                 f"is not one a kernel structure may hold ({sorted(_C_TYPES)} "
                                 "and pointers)")
            if len(stars) > 1:
                raise ValueError(f"{name}.{field}: pointers to pointers are not supported")
            if base not in _C_TYPES:
                kind = ctypes.c_void_p
            else:
                kind = ctypes.POINTER(_C_TYPES[base]) if stars else _C_TYPES[base]
            fields.append((field, kind))
    return fields


def header_constants(header: Path) -> dict[str, int]:
    """The integer constants a kernel header defines (``#define NAME <integer>``)."""
    return {name: int(value) for name, value in
            re.findall(r"^#define (\w+) (-?\d+)\b", header.read_text(), flags=re.M)}


def structure(header: Path, name: str) -> type[ctypes.Structure]:
    """A ctypes structure of ``typedef struct {...} <name>;`` as ``header`` declares it."""
    return type(name, (ctypes.Structure,), {"_fields_": header_fields(header.read_text(), name)})


def prefer_library(path: Path) -> None:
    """Look for the kernels in ``path`` first (an FMU's own binary), unless already loaded."""
    if path not in _preferred:
        _preferred.append(path)


def header_digest(path: Path) -> str:
    """The first 16 hex digits of the SHA-256 of a kernel's header (what setup.py compiles in);
    '' where the header is not shipped.
    """
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()[:16]
    except OSError:
        return ""


class ModelKernel:
    """One model's kernel: its library, checked against the structures of its header.

    The library exports ``<prefix>_struct_size(which)`` (sizeof of ``structs[which]``),
    ``<prefix>_header_digest()`` and ``functions`` (name: (argtypes, restype)); the first
    function tells a binary with this kernel from one without it.
    """

    def __init__(self, name: str, header: Path, prefix: str, structs: Sequence[str],
                 functions: dict[str, tuple[list[Any], Any]]) -> None:
        self.name, self.header, self.prefix = name, header, prefix
        self.structs = {struct: structure(header, struct) for struct in structs}
        self.functions = functions
        self._loaded: list[ctypes.CDLL | None] = []

    def _candidates(self) -> list[Path]:
        explicit = os.environ.get(ENV_LIBRARY)
        if explicit:
            return [Path(explicit)]
        here = self.header.parent.parent
        return [*_preferred, *(here / f"_{self.name}{suffix}"
                               for suffix in importlib.machinery.EXTENSION_SUFFIXES)]

    def _exports(self, path: Path) -> bool:
        """Whether a binary has this kernel (an FMU binary without it: the Windows one, say)."""
        try:
            return hasattr(ctypes.CDLL(str(path)), next(iter(self.functions)))
        except OSError:
            return False

    def _load(self) -> ctypes.CDLL | None:
        if os.environ.get(ENV_SELECT, "").lower() == "numpy":
            return None
        for path in self._candidates():
            if path.exists() and (path not in _preferred or self._exports(path)):
                try:
                    lib = ctypes.CDLL(str(path))
                    functions = {name: getattr(lib, name) for name in self.functions}
                except (OSError, AttributeError) as exc:
                    _log.warning("native %s %s unusable (%s); using the numpy reference",
                                 self.name, path, exc)
                    return None
                stale = self._layout_mismatch(lib)
                if stale:
                    _log.warning("native %s %s was built from other sources (%s; rebuild: "
                                 "pip install -e .); using the numpy reference", self.name,
                                 path, stale)
                    return None
                for name, (argtypes, restype) in self.functions.items():
                    functions[name].argtypes, functions[name].restype = argtypes, restype
                return lib
        _log.warning("native %s not built (no C compiler at install?); using the numpy "
                     "reference", self.name)
        return None

    def _layout_mismatch(self, lib: ctypes.CDLL) -> str:
        """'' when the library was built from this header, else what differs: the header's
        digest where both sides know it, and the structures' sizes always.
        """
        try:
            size = getattr(lib, f"{self.prefix}_struct_size")
            digest = getattr(lib, f"{self.prefix}_header_digest")
        except AttributeError as missing:
            return f"it has no {str(missing).rsplit(' ', 1)[-1].strip(chr(39))}"
        size.argtypes, size.restype = [ctypes.c_int], ctypes.c_long
        digest.argtypes, digest.restype = [], ctypes.c_char_p
        differ = [f"{name} is {size(which)} bytes there, {ctypes.sizeof(struct)} here"
                  for which, (name, struct) in enumerate(self.structs.items())
                  if size(which) != ctypes.sizeof(struct)]
        built, shipped = (digest() or b"").decode(), header_digest(self.header)
        if built and shipped and built != shipped:
            differ.insert(0, f"its {self.header.name} digest is {built}, the installed one "
                          f"{shipped}")
        return "; ".join(differ)

    def library(self) -> ctypes.CDLL | None:
        """The kernel's library, loaded once; None selects the numpy reference."""
        if not self._loaded:
            self._loaded.append(self._load())
        return self._loaded[0]

    def available(self) -> bool:
        return self.library() is not None

    def address(self, function: str) -> int:
        """The address of one of the kernel's functions (a plan's step, native_io)."""
        lib = self.library()
        if lib is None:
            raise RuntimeError(f"the native {self.name} is not loaded")
        address = ctypes.cast(getattr(lib, function), ctypes.c_void_p).value
        assert address is not None
        return address


def pointer(array: np.ndarray, kind: Any = ctypes.c_double) -> Any:
    """A ctypes pointer to a C-contiguous array (kept alive by the caller)."""
    if not array.flags.c_contiguous:
        raise ValueError("kernel arrays must be C-contiguous")
    return ctypes.cast(array.ctypes.data, ctypes.POINTER(kind))


def doubles(values: Any) -> np.ndarray:
    """A fresh C-contiguous float64 copy."""
    return np.array(values, dtype=np.float64, order="C", copy=True)


def array_fields(struct: type[ctypes.Structure]) -> dict[str, Any]:
    """The pointer fields of a structure to int or double, with their numpy element types."""
    kinds = {ctypes.POINTER(ctypes.c_int): np.int32, ctypes.POINTER(ctypes.c_double): np.float64}
    return {name: kinds[kind] for name, kind in struct._fields_  # type: ignore[misc]
            if kind in kinds}


class Bound:
    """A ctypes structure plus the arrays it points to (kept alive here)."""

    def __init__(self, struct: ctypes.Structure) -> None:
        self.struct = struct
        self.arrays: dict[str, np.ndarray] = {}
        self.address = ctypes.addressof(struct)

    def set_array(self, name: str, array: np.ndarray) -> np.ndarray:
        """Point field ``name`` at ``array`` (float64 or int32, C-contiguous)."""
        kind = ctypes.c_int if array.dtype == np.int32 else ctypes.c_double
        if array.dtype not in (np.float64, np.int32):
            raise TypeError(f"kernel field {name}: unsupported dtype {array.dtype}")
        self.arrays[name] = array
        setattr(self.struct, name, pointer(array, kind))
        return array
