"""The paper's 3D statements (SI §2-3, Fig. 3, SI Figs. 6-8) as claims with computed verdicts.

Each claim (:mod:`.fig3`, :mod:`.prestrain`, :mod:`.sphere`, :mod:`.calibration`) names the scene and the probes it is
judged on, computes its number per seed from stored scene records (:mod:`lattice.scenes.records`)
with the library's own measures (:mod:`.measures`), gives it an interval over seeds beside the
controls, and gets its verdict from its checks (:mod:`.core`). :mod:`.evaluate` judges records
from a folder or from runs made now; :mod:`.pages` writes the docs' tables; :data:`PROVIDER` is
what ``nsim verify --scenes`` and ``nsim docs`` reach through an entry point.
"""

from .core import (VERDICTS, REGISTRY, Check, Estimate, Outcome, SceneClaim, SceneVerdict, at_least, at_most,
                   over_seeds, scene_claim, verdict_from, within)
from . import fig3, prestrain, sphere, calibration  # noqa: E402,F401  (registration order: the paper's)
from .evaluate import PRESET_ORDER, judge, load_records, presets_in, run_records, scenes_needed, verdicts_from_records
from .pages import RECORDS_FOLDER, result_pages, verdict_table
from .provider import PROVIDER, SceneVerdicts

__all__ = ["VERDICTS", "REGISTRY", "Check", "Estimate", "Outcome", "SceneClaim", "SceneVerdict", "at_least",
           "at_most", "over_seeds", "scene_claim", "verdict_from", "within", "PRESET_ORDER", "judge",
           "load_records", "presets_in", "run_records", "scenes_needed", "verdicts_from_records",
           "RECORDS_FOLDER", "result_pages", "verdict_table", "PROVIDER", "SceneVerdicts"]
