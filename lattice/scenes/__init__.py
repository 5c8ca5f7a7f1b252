"""The paper's experiments end to end: the checks that refuse a cell which does not fit its
sphere (checks), what a scene returns (results), the scene builders (builders), their presets
(presets), the result cache and calibrations (cache), the NSIM runs (runners), the scenes by name
with run_scene (registry), the figures (figures), and the stored runs a verdict is computed from
(records).
"""

from .checks import (SceneGeometryError, MAX_BOND_STRAIN, BALL_SHAPE, ELLIPSOID_SHAPE, MIN_GAP,
                     MIN_CELL_RADIUS, cell_strain, check_pinned_sphere, check_ellipsoid_cell,
                     check_prestrain, physical_flags, max_bond_strain)
from .results import (SceneResult, BodySceneResult, SceneRun, calibration_dict, solver_dict, scene_timings,
                      common_results, probe_arrays, decay_fields)
from .builders import homogeneous_prestrain, homogeneous_prestrain_series, pinned_sphere, ellipsoid_cell
from .presets import PRESETS, preset_params, validate_params
from .cache import (CACHE_EPOCH, reference_rule, cached_reference, ReferenceBeside, cached_macro,
                    Calibrations, scene_calibrations)
from .runners import (run_homogeneous_prestrain, run_pinned_sphere, run_ellipsoid_cell, run_reference_curve,
                      run_macro_calibration)
from .registry import SceneEntry, REGISTRY, SCENES, scene_entry, check_scene, run_scene
from .figures import write_figures
from .records import RECORD_SCHEMA, SceneRecord, record_paths, write_record, read_record, read_records

__all__ = ["SceneGeometryError", "MAX_BOND_STRAIN", "BALL_SHAPE", "ELLIPSOID_SHAPE", "MIN_GAP",
           "MIN_CELL_RADIUS", "cell_strain", "check_pinned_sphere", "check_ellipsoid_cell",
           "check_prestrain", "physical_flags", "max_bond_strain", "SceneResult", "BodySceneResult",
           "SceneRun", "calibration_dict", "solver_dict", "scene_timings", "common_results",
           "probe_arrays", "decay_fields", "homogeneous_prestrain", "homogeneous_prestrain_series",
           "pinned_sphere", "ellipsoid_cell", "PRESETS", "preset_params", "validate_params", "CACHE_EPOCH",
           "reference_rule", "cached_reference", "ReferenceBeside", "cached_macro", "Calibrations",
           "scene_calibrations", "run_homogeneous_prestrain", "run_pinned_sphere", "run_ellipsoid_cell",
           "run_reference_curve", "run_macro_calibration", "SceneEntry", "REGISTRY", "SCENES",
           "scene_entry", "check_scene", "run_scene", "write_figures", "RECORD_SCHEMA", "SceneRecord",
           "record_paths", "write_record", "read_record", "read_records"]
