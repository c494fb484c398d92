"""Every number the paper gives, once (Kalayeh & Charalambides, Sensors 2018).

Equation and section numbers are the paper's; docs/paper.md explains each number and
the checks behind the ones the code corrects. SI unless the name says otherwise.
"""

from __future__ import annotations

import types
from collections.abc import Mapping

#: Eq. 4: alpha H = ALPHA_COEFF (U/H)^ALPHA_EXPONENT, an empirical fit to FE results.
ALPHA_COEFF = 1.6718
ALPHA_EXPONENT = 0.5313

#: The fabricated sensor of section 3.1, in micrometres: a 3 x 3 mm probe on a 1 mm layer.
GEOMETRY_UM: Mapping[str, float] = types.MappingProxyType(
    {
        "H": 1000.0,
        "L_p": 1500.0,
        "w_p": 3000.0,
        "T_e": 100.0,
        "T_p": 300.0,
        "S_b": 600.0,
        "D_e": 20.0,
        "D_p": 1000.0,
        "w_e": 1000.0,
    }
)

#: Relative permittivity: NOT given by the paper. 2.48 makes its q and gamma
#: reproduce Table 1's dC to a few per cent (docs/paper.md §5); PDMS is quoted at 2.3-2.8.
EPS_R_CHOSEN = 2.48

#: Eq. 18 (FE inverse analysis), Pa.
C10 = 70.25e3
C01 = 39.53e3
#: Section 4 prints mu0 = 224.02 kPa, which its own C10, C01 do not give (docs/paper.md §7).
MU0_PRINTED = 224.02e3
#: Section 5.2: the capacitance correction of the 20 um sensor.
Q = 0.2469
GAMMA = -0.2720

#: The paper's deterministic fit in the package's parameters (mu0 = 2 (C10 + C01), eq. 15).
PARAMETERS: Mapping[str, float] = types.MappingProxyType(
    {"mu0": 2.0 * (C10 + C01), "q": Q, "gamma": GAMMA}
)
#: The same with C1 = 2 C10, C2 = -2 C01 (eq. 15) and the Mooney-Rivlin constants.
VALUES: Mapping[str, float] = types.MappingProxyType(
    {
        "C1": 2.0 * C10,
        "C2": -2.0 * C01,
        "C10": C10,
        "C01": C01,
        "mu0": PARAMETERS["mu0"],
        "q": Q,
        "gamma": GAMMA,
    }
)

#: Fig. 12: q and gamma fitted for three electrode gaps D_e (um); the data are not given.
FIG12: Mapping[float, Mapping[str, float]] = types.MappingProxyType(
    {
        20.0: types.MappingProxyType({"q": 2.52, "gamma": -0.27}),
        50.0: types.MappingProxyType({"q": 2.10, "gamma": -0.07}),
        100.0: types.MappingProxyType({"q": 0.42, "gamma": 0.13}),
    }
)
