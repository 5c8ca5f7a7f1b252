"""The paper's own numbers: Supplementary Table 1 and the conversion factors of SI §1.3."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from importlib.resources import files

import numpy as np

from ..errors import DataError
from ._io import Column, read_table
from ._stress import DecayFit, fit_decay

__all__ = ["GelDecay", "load_table1", "load_conversion_factors", "table1_example"]


def _data(name: str):
    return files("nsim_theory").joinpath("data", name)


def load_table1() -> dict[str, dict[str, np.ndarray]]:
    """``{gel: {"r_um": ..., "F_eff_pN": ...}}`` from the shipped ``table1.csv``."""
    path = _data("table1.csv")
    tab = read_table(str(path), [Column("gel", "str"), Column("r_um", positive=True),
                                 Column("F_eff_pN", positive=True)])
    out: dict[str, dict[str, np.ndarray]] = {}
    for gel in dict.fromkeys(tab["gel"]):
        m = tab["gel"] == gel
        out[str(gel)] = {"r_um": tab["r_um"][m], "F_eff_pN": tab["F_eff_pN"][m]}
    return out


def load_conversion_factors() -> dict[str, float]:
    """``{gel: a_Pa_per_pN}`` (the paper's ~2, ~3, ~10)."""
    data = json.loads(_data("conversion_factors.json").read_text(encoding="utf-8"))
    return {g: float(v["a_Pa_per_pN"]) for g, v in data["gels"].items()}


@dataclass(frozen=True)
class GelDecay:
    """One gel of Table 1: σ = a F_eff and its decay fit."""

    name: str
    a_Pa_per_pN: float
    r_um: np.ndarray = field(repr=False)
    F_eff_pN: np.ndarray = field(repr=False)
    stress_Pa: np.ndarray = field(repr=False)
    decay: DecayFit = field(repr=False)

    def summary(self) -> dict:
        d = self.decay
        return {"name": self.name, "decay_exponent": d.decay_exponent, "ci": list(d.ci),
                "ci_method": d.ci_method, "ci_bootstrap": list(d.ci_bootstrap), "bootstrap_note": d.bootstrap_note,
                "ci_t": list(d.ci_t), "confidence": d.confidence, "n_points": d.n_points,
                "n_boot_used": d.n_boot_used, "a_Pa_per_pN": self.a_Pa_per_pN,
                "stress_at_r_min_Pa": float(self.stress_Pa[np.argmin(self.r_um)]),
                "r_range_um": list(d.r_range_um),
                "consistent_with_r-2": d.consistent_with(2.0),
                "consistent_with_r-3": d.consistent_with(3.0),
                "consistent_with_r-2_t": d.consistent_with(2.0, interval="t"),
                "consistent_with_r-3_t": d.consistent_with(3.0, interval="t")}


def table1_example(*, n_boot: int = 4000, confidence: float = 0.95, seed: int = 0) -> list[GelDecay]:
    """Fit σ(r) ∝ r^(−p) for each gel of Table 1 (bootstrap over the table's rows)."""
    table, factors = load_table1(), load_conversion_factors()
    out = []
    for gel, cols in table.items():
        if gel not in factors:
            raise DataError(f"no conversion factor for gel {gel!r}", file="conversion_factors.json")
        a = factors[gel]
        s = a * cols["F_eff_pN"]
        fit = fit_decay(cols["r_um"], s, n_boot=n_boot, confidence=confidence, rng=seed)
        out.append(GelDecay(gel, a, cols["r_um"], cols["F_eff_pN"], s, fit))
    return out
