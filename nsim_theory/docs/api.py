"""API reference stubs: one page per public module, filled from docstrings by mkdocstrings."""

from __future__ import annotations

__all__ = ["MODULES", "api_pages"]

#: (module, one-line role) in reading order
MODULES = (
    ("nsim_theory", "top level: Law, effective_force, the catalog, the errors"),
    ("nsim_theory.laws", "the Law type"),
    ("nsim_theory.catalog", "named laws"),
    ("nsim_theory.exact", "F_eff at any precision (mpmath)"),
    ("nsim_theory.numeric", "vectorised float64 F_eff"),
    ("nsim_theory.symbolic", "closed forms, weak series, strong regime (sympy)"),
    ("nsim_theory.stability", "where each F_eff method can be trusted"),
    ("nsim_theory.claims", "the claims registry of SI §4"),
    ("nsim_theory.errors", "the error hierarchy"),
    ("nsim_theory.inference", "NSIM on measured data"),
    ("nsim_theory.reference", "reference data for other implementations"),
    ("nsim_theory.bench", "the benchmark suite protocol"),
    ("lattice", "3D spring networks: the public API in one namespace"),
    ("lattice.network", "the model: networks, boundaries, energy, equilibrium, rigid bodies"),
    ("lattice.solve", "Newton-Krylov minimisation, load paths, linear algebra, the direct factorisation"),
    ("lattice.measure", "probe stiffness, force-displacement curves, local stress"),
    ("lattice.nsim", "NSIM in 3D: reference curve, macro box, inference on probes, metrics, Lame"),
    ("lattice.scenes", "the paper's experiments: builders, presets, cache, runners, registry"),
    ("lattice.run", "faces: the scene command, sweeps, VTK export, the reference-data provider"),
)


def api_pages() -> dict[str, str]:
    pages = {}
    index = ["# API reference", "", "Rendered from the docstrings by mkdocstrings.", ""]
    for mod, role in MODULES:
        pages[f"api/{mod}.md"] = f"# `{mod}`\n\n{role.capitalize()}.\n\n::: {mod}\n"
        index.append(f"- [`{mod}`]({mod}.md): {role}")
    pages["api/index.md"] = "\n".join(index) + "\n"
    return pages
