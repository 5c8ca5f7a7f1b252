"""NSIM on measured data: optical-tweezer traces and bulk rheology in, local stress out.

Stages (each usable alone): :func:`fit_trace` (SI §1.1), :func:`combine_remote`
(SI §1.2), :func:`macro_modulus` and :func:`calibrate` (SI §1.3), :func:`infer_stress`
(Eq. 1) with :func:`method_error` (NSIM's own error at each location's stiffening ratio, from
the data's a(R), and the regime), :func:`fit_decay`, :func:`master_curve` (Fig. 4d); :func:`run_pipeline` chains
them on files read by :func:`read_locations`, :func:`read_traces`, :func:`read_macro`.
:func:`make_synthetic` makes data with a known answer, and :func:`measure_coverage` counts how
often the reported stress intervals hold the input stress; :func:`table1_example` fits the paper's
Supplementary Table 1. Units are in the names (µm, s, pN, Pa, V).
"""

from ._calibration import Calibration, MacroCurve, calibrate, curves_at_ratio, macro_modulus
from ._coverage import CoverageCell, CoverageResult, CoverageRun, measure_coverage
from ._example import GelDecay, load_conversion_factors, load_table1, table1_example
from ._io import Column, Table, atomic_directory, read_table, write_csv
from ._method import REGIMES, MethodError, method_error, regime_of, theory_local_factor
from ._pipeline import PipelineResult, read_locations, read_macro, read_traces, run_pipeline
from ._reference import ReferenceCurve, combine_remote, isotonic_increasing, reference_from_arrays
from ._stress import FLAGS, DecayFit, MasterCurve, StressMap, fit_decay, infer_stress, master_curve
from ._synthetic import SyntheticData, effective_force_law, make_synthetic, power_law_field
from ._traces import TRACE_STATUS, TraceResult, TraceSetup, fit_trace, process_traces

__all__ = [
    "TraceSetup", "TraceResult", "TRACE_STATUS", "fit_trace", "process_traces",
    "ReferenceCurve", "combine_remote", "reference_from_arrays", "isotonic_increasing",
    "MacroCurve", "macro_modulus", "Calibration", "calibrate", "curves_at_ratio",
    "REGIMES", "MethodError", "method_error", "regime_of", "theory_local_factor",
    "FLAGS", "StressMap", "infer_stress", "DecayFit", "fit_decay", "MasterCurve", "master_curve",
    "SyntheticData", "make_synthetic", "effective_force_law", "power_law_field",
    "GelDecay", "load_table1", "load_conversion_factors", "table1_example",
    "PipelineResult", "run_pipeline", "read_locations", "read_traces", "read_macro",
    "Column", "Table", "read_table", "write_csv", "atomic_directory",
    "measure_coverage", "CoverageRun", "CoverageCell", "CoverageResult",
]
