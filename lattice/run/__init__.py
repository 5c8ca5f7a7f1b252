"""Faces over the library: the ``nsim scene`` command, resumable sweeps (of any scene, and of the
NSIM scenes with their records), VTK export and the lattice's reference-data provider.
"""

from .caches import default_scene_cache, SCENE_CACHE
from .sweep import (SweepError, Task, TaskReport, SweepResult, ParamSpec, resolve_scene, scene_parameters,
                    expand_tasks, run_sweep, aggregate, scalars)
from .scene_tasks import scene_task, record_folder, task_record_paths, scene_run_command
from .scene_sweep import run_scene_sweep, scene_tasks_of, canonical_overrides
from .vtk import write_vtk, write_scene_vtk, read_vtk
from .provider import PROVIDER, CASES, generate, compute, network_from_case
from .cli import register_scene, add_scene_options, preset_options

__all__ = ["default_scene_cache", "SCENE_CACHE", "SweepError", "Task", "TaskReport", "SweepResult",
           "ParamSpec", "resolve_scene", "scene_parameters", "expand_tasks", "run_sweep", "aggregate",
           "scalars", "scene_task", "record_folder", "task_record_paths", "scene_run_command",
           "run_scene_sweep", "scene_tasks_of", "canonical_overrides", "write_vtk", "write_scene_vtk",
           "read_vtk", "PROVIDER", "CASES", "generate", "compute", "network_from_case", "register_scene",
           "add_scene_options", "preset_options"]
