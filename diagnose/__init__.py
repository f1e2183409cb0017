"""Mismatch signatures, significance levels and verdicts (the paper's Sections 4 and 5).

Plain arrays in, one result object out::

    sig = signatures(h, h0, noise_level=se)          # η, σ, α, β per channel
    base = signatures(h_nominal, h0)                 # optional noise floor
    tol = Tolerance.from_model(model, lags)          # model: anything with perturbed() and markov()
    diag = diagnose(sig, baseline=base, tolerance=tol)
    diag.conclusions()                               # {"p12": ["time_constant", "delay"], ...}

With a batch of nominal records the noise floor is measured instead (per-channel
spread, false alarms held per run, detectability and "inconclusive")::

    stats = [verdict_statistics(signatures(hb, h0), hb, foptd_changes(hb, h0)) for hb in nominal_estimates]
    null = NullSpread.from_statistics(stats)
    stats = verdict_statistics(sig, h, foptd_changes(h, h0))
    diag = diagnose(sig, tolerance=tol, null=null, statistics=stats)
"""

from ._signatures import Signatures, signatures
from ._significance import significance
from .absent import AbsentChannel, ChannelStatus, absent_channels
from .delay_fit import delay_shift, foptd_changes, foptd_parameters
from .errors import DiagnoseError
from .lag import FractionalShift, first_nonzero_lag, fractional_shift, shift_by_fit
from .null import NullSpread, VerdictStatistics, family_level, information_factor, verdict_statistics
from .refit import FOPTDFit, foptd_markov, refit_foptd
from .refit_structure import StructureFit, refit_structure
from .settings import LagRule, Thresholds
from .tolerance import PerturbableModel, Tolerance
from .verdict import ChannelVerdict, DelayVerdict, Diagnosis, GainVerdict, TimeConstantVerdict, diagnose

__all__ = [
    "signatures",
    "Signatures",
    "significance",
    "first_nonzero_lag",
    "shift_by_fit",
    "fractional_shift",
    "FractionalShift",
    "LagRule",
    "Thresholds",
    "Tolerance",
    "PerturbableModel",
    "diagnose",
    "Diagnosis",
    "ChannelVerdict",
    "DelayVerdict",
    "TimeConstantVerdict",
    "GainVerdict",
    "ChannelStatus",
    "AbsentChannel",
    "absent_channels",
    "DiagnoseError",
    "refit_foptd",
    "FOPTDFit",
    "foptd_markov",
    "refit_structure",
    "StructureFit",
    "delay_shift",
    "foptd_changes",
    "foptd_parameters",
    "NullSpread",
    "VerdictStatistics",
    "verdict_statistics",
    "family_level",
    "information_factor",
]
