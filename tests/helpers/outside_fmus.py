"""Controller FMUs written without this project's code (pythonfmu scripts)."""

from __future__ import annotations

import re
from pathlib import Path


def build_outside_fmu(source: str, folder: Path) -> Path:
    """The FMU of a pythonfmu script, built with pythonfmu's own tool chain into ``folder``
    (the script is named after its slave class)."""
    from pythonfmu.builder import FmuBuilder

    match = re.search(r"^class (\w+)\(Fmi2Slave\)", source, re.MULTILINE)
    assert match, "no Fmi2Slave class in the script"
    script = folder / f"{match.group(1).lower()}.py"
    script.write_text(source)
    return Path(FmuBuilder.build_FMU(script, dest=folder))

THIRD_PARTY = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class ThirdPartyRateFeedback(Fmi2Slave):
    """Sensor-rate feedback written without this project's code: v = gain * d(v_sens)/dt.

    A collocated pair's sensor voltage is -B^T q / C_p, so this is velocity feedback
    u = B v = -gain B B^T q' / C_p: damping for gain > 0."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.gain = 2e-3
        self.v_sens = [0.0, 0.0]
        self.previous = [0.0, 0.0]
        self.v_act = [0.0, 0.0]
        self.register_variable(Real("gain", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))
        for k in range(2):
            self.register_variable(Real(f"v_sens[{k + 1}]", causality=Fmi2Causality.input,
                                        variability=Fmi2Variability.continuous,
                                        getter=lambda k=k: self.v_sens[k],
                                        setter=lambda v, k=k: self.v_sens.__setitem__(k, v)))
            self.register_variable(Real(f"v_act[{k + 1}]", causality=Fmi2Causality.output,
                                        variability=Fmi2Variability.continuous,
                                        getter=lambda k=k: self.v_act[k]))

    def do_step(self, t, h):
        for k in range(2):
            self.v_act[k] = self.gain * (self.v_sens[k] - self.previous[k]) / h * 1e3
            self.previous[k] = self.v_sens[k]
        return True
'''
