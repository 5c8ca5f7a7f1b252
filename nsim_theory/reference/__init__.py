"""Reference data for other NSIM implementations: generate, ship, export, check.

The shipped file (``data/nsim-reference-v1.json``, schema ``nsim-reference-v1.schema.json``
beside this module) holds F_eff, k_lin and x_eff at 30 significant digits for every
catalog law and a few hard laws over sigma in [1e-12, 1e8], weak-regime series
coefficients and strong-regime limits as exact strings, and small deterministic lattice
cases. Cases come from *providers* registered in the ``nsim.reference_providers``
entry-point group (this package's :data:`~nsim_theory.reference.theory.PROVIDER`, the
lattice package's), so nsim_theory never imports lattice.

* :func:`load` / :func:`schema` / :func:`validate` — the shipped data and its schema;
* :func:`generate` — recompute every case (``nsim reference generate``);
* :func:`check` — compare a candidate document with the reference, per case.
"""

from .compare import CaseResult, CheckReport, check
from .document import (FILE_NAME, SCHEMA_FILE, VERSION, ReferenceFormatError, data_path, dumps, load, read,
                       schema, validate)
from .providers import Provider, generate, providers

__all__ = ["VERSION", "FILE_NAME", "SCHEMA_FILE", "ReferenceFormatError", "load", "read", "schema",
           "validate", "data_path", "dumps", "Provider", "providers", "generate", "check", "CheckReport",
           "CaseResult"]
