"""Truths other than the dissertation's, for twin campaigns made in the tests."""

from __future__ import annotations

from dataclasses import replace

from mill_ident.model.params import FrictionParams, Harmonic, MotorParams, Params, RippleParams
from mill_ident.twin import TwinConfig

#: The dissertation's axis (model.md table), as the thesis-x preset has it.
TRUTH_THESIS = Params(
    motor=MotorParams(K=342.24, c_v=0.005, f_c=0.1666),
    ripple=RippleParams(31.93, (Harmonic(1, 0.0, 0.10, 2.93), Harmonic(2, 0.0105, 0.0067, 3.70),
                               Harmonic(6, 0.0049, 0.000685, 4.33))),
    friction=FrictionParams(a0=0.16, a1=0.19, v0=2.0, a2=0.005, a3=0.0066, sigma0=120.0, sigma1=0.6,
                            a3_dyn=0.0066))

#: A stiffer, lighter axis: K 500, P 24 mm, odd orders {1, 3, 5}, sampled at 0.5 ms, twice the noise.
TRUTH_ODD = Params(
    campaign="odd-orders",
    motor=MotorParams(K=500.0, c_v=0.008, f_c=0.25, offset=0.0),
    ripple=RippleParams(24.0, (Harmonic(1, 0.004, 0.06, 1.1), Harmonic(3, 0.012, 0.01, 5.2),
                               Harmonic(5, 0.006, 0.004, 0.4))),
    friction=FrictionParams(a0=0.22, a1=0.12, v0=3.0, a2=0.008, a3=0.015, sigma0=200.0, sigma1=0.9,
                            a3_dyn=0.015),
)
CONFIG_ODD = replace(TwinConfig(name="odd-orders"), sample_time=0.5e-3, process_noise=0.004)

#: A heavier axis: K 250, P 40 mm, orders {2, 4, 7} with no fundamental, 2 ms sampling, three times the noise.
TRUTH_HEAVY = Params(
    campaign="heavy",
    motor=MotorParams(K=250.0, c_v=0.012, f_c=0.4, offset=0.0),
    ripple=RippleParams(40.0, (Harmonic(2, 0.01, 0.05, 0.7), Harmonic(4, 0.004, 0.02, 2.5),
                               Harmonic(7, 0.003, 0.008, 3.9))),
    friction=FrictionParams(a0=0.3, a1=0.1, v0=5.0, a2=0.012, a3=0.02, sigma0=300.0, sigma1=1.0,
                            a3_dyn=0.02),
)
CONFIG_HEAVY = replace(TwinConfig(name="heavy"), sample_time=2e-3, process_noise=0.006,
                       measurement_noise=2e-5, encoder_resolution=1e-4)
