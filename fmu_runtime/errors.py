"""The error a model raises for a bad parameter, carried as such to the FMI layer.

Model code (``fmu_plate``, ``fmu_controller``) raises ``ParameterError`` naming the parameter(s)
at fault; the slave refuses a value at set time when the rule it broke names that parameter,
by the names the error carries, never by searching its message. No FMI here.
"""

from __future__ import annotations

from collections.abc import Sequence


class ParameterError(ValueError):
    """``names``: the parameter(s) at fault (declared names, without an index); ``reason``:
    what is wrong, completing "parameter 'NAME' ..." (e.g. "must be > 0 (got -1)"); ``also``:
    further parameters the rule involves, which the reason names itself; ``text``: the whole
    message, where it does not read "parameter 'NAME' ...".
    """

    def __init__(self, names: str | Sequence[str], reason: str,
                 also: Sequence[str] = (), text: str | None = None) -> None:
        named = (names,) if isinstance(names, str) else tuple(names)
        self._arguments = (named, reason, tuple(also), text)
        self.names = (*named, *also)
        self.reason = reason
        if text is None:
            text = (f"parameter '{named[0]}' {reason}" if len(named) == 1 else
                    f"parameters {', '.join(repr(n) for n in named)}: {reason}")
        super().__init__(text)  # (``text``: a message that does not open with the names)

    def __reduce__(self) -> tuple[type, tuple]:  # pickled whole, e.g. back from a dask worker
        return type(self), self._arguments

    def concerns(self, name: str) -> bool:
        """Whether the variable ``name`` (``zeta[2]`` included) is one this error names."""
        return name in self.names or name.split("[")[0] in self.names


class InconsistentParameters(ParameterError):
    """A rule that involves several parameters (a patch on the plate, no overlap, ...) failed.

    An FMU checks these only once all parameters are set (at the end of initialization), so a
    user can change them one at a time.
    """
