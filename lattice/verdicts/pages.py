"""The docs page of the 3D verdicts, generated from the records under ``docs/records`` (nothing in it
is typed by hand): one table per preset, each claim with ours over seeds, the paper's value and the
verdict, then the records it came from; after the presets, one section per claim with its
statement, what it is judged on and, per preset, the controls, the checks and what holds.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Sequence

import numpy as np

from nsim_theory.errors import DataError

from ..scenes import CACHE_EPOCH, SceneRecord
from .core import REGISTRY, SceneVerdict
from .evaluate import load_records, presets_in, verdicts_from_records
from .figures import figure_names
from .rereference import (REREFERENCED_SCENES, judge_with_reference, mismatch, read_reference_record,
                          reference_label, rereferenced_ids)

__all__ = ["RECORDS_FOLDER", "REFERENCES_FOLDER", "PAGE", "verdict_table", "claim_sections", "reference_records",
           "reference_section", "result_pages"]

#: the records' folder under docs/, and the generated page's path there
RECORDS_FOLDER = "records"
PAGE = "verdicts-3d.md"
#: under the records' folder: reference-curve records of other sizes or boundaries, one root each
#: (``references/NAME/reference-curve/PRESET/seed-S.json``), judged against by reference_section
REFERENCES_FOLDER = "references"


def _md(text: str) -> str:
    """Plain text in a Markdown table cell: no links, emphasis or cell breaks from its characters."""
    out = str(text).replace("\n", " ")
    for ch in "\\[]|*_`":
        out = out.replace(ch, "\\" + ch)
    return out


def claim_anchor(cid: str) -> str:
    """The anchor MkDocs (Python-Markdown's toc) gives the heading ``### `cid` ``."""
    return re.sub(r"[-\s]+", "-", re.sub(r"[^\w\s-]", "", cid).strip().lower())


def verdict_table(verdicts: Sequence[SceneVerdict]) -> list[str]:
    """Markdown lines: one row per verdict (claim, ours, the paper's, verdict linked to the claim's section)."""
    lines = ["| claim | ours (mean [95 % interval], seeds) | paper | verdict |", "|---|---|---|---|"]
    for v in verdicts:
        o = v.outcome
        ours = f"{o.ours.text()} ({o.ours.n})" if o.ours is not None else "-"
        lines.append(f"| `{v.id}` | {_md(ours)} | {_md(v.claim.paper)} "
                     f"| [**{v.verdict}**](#{claim_anchor(v.id)}) |")
    return lines


_PASSED = {True: "passed", False: "failed", None: "open"}


def _preset_items(v: SceneVerdict) -> list[str]:
    """Markdown list lines: what ``v`` found at its preset."""
    o = v.outcome
    head = f"- **Preset `{v.preset}`: {v.verdict}.**"
    if o.ours is not None:
        seeds = ", ".join(map(str, o.ours.seeds))
        head += f" Ours: {_md(o.ours.text())} — {_md(o.ours.interval_kind)}; seeds {seeds}."
    elif o.evidence:
        head += f" {_md(o.evidence)}."
    lines = [head]
    sub = []
    if o.controls:
        sub.append("Controls: " + "; ".join(f"{_md(k)}: {_md(e.text())}" for k, e in o.controls.items()))
    if o.beside:
        sub.append("Beside it: " + "; ".join(f"{_md(k)}: {_md(e.text())}" for k, e in o.beside.items()))
    for c in o.checks:
        form = "" if c.form == "printed" else f" ({_md(c.form)} form)"
        sub.append(f"Check{form}: `{c.method}` on {_md(c.value)}: **{_PASSED[c.passed]}**")
    if o.ours is not None:
        sub.append("What holds: " + _md(v.correct_form or ("as printed" if v.verdict == "holds" else o.evidence)))
    lines += [f"    - {s}" for s in sub]
    return lines


def claim_sections(verdicts: Sequence[SceneVerdict]) -> list[str]:
    """Markdown lines: one section per claim (in the order of ``verdicts``' first preset) with its
    statement, source, the paper's value, what it is judged on and each preset's findings."""
    by_claim: dict[str, list[SceneVerdict]] = {}
    for v in verdicts:
        by_claim.setdefault(v.id, []).append(v)
    lines: list[str] = []
    for cid, vs in by_claim.items():
        c = vs[0].claim
        lines += [f"### `{cid}`", "",
                  f"- **Statement** ({_md(c.source)}): {_md(c.statement)}",
                  f"- **Paper:** {_md(c.paper)}",
                  f"- **Judged on** ({_md(', '.join(c.scenes))}): {_md(c.selection)}"]
        for v in vs:
            lines += _preset_items(v)
        lines.append("")
    return lines


def _provenance(folder: Path, preset: str) -> list[str]:
    rows = ["| scene | seeds | library | cache epoch | command (seed 0 or first) |", "|---|---|---|---|---|"]
    for scene_dir in sorted(p for p in folder.iterdir() if p.is_dir()):
        files = sorted((scene_dir / preset).glob("seed-*.json"))
        if not files:
            continue
        doc = json.loads(files[0].read_text(encoding="utf-8"))["data"]
        seeds = ", ".join(f.stem.split("-", 1)[1] for f in files)
        rows.append(f"| {scene_dir.name} | {seeds} | {doc.get('library_version')} | {doc.get('cache_epoch')} | "
                    f"`{doc.get('command', '')}` |")
    return rows


def reference_records(folder: str | Path) -> list[tuple[Path, SceneRecord]]:
    """The reference-curve records the cell scenes can be judged against, by radius: those under
    ``folder/references/`` and every preset's own reference curve."""
    folder = Path(folder)
    paths = sorted((folder / REFERENCES_FOLDER).glob("*/reference-curve/*/seed-*.json"))
    paths += sorted(folder.glob("reference-curve/*/seed-*.json"))
    found = [(p, read_reference_record(p)) for p in paths]
    return sorted(found, key=lambda pr: (float(pr[1].summary["params"]["radius"]), len(pr[1].arrays["reference_seeds"])))


def _cell(v: SceneVerdict) -> str:
    o = v.outcome
    if o.ours is None or not np.isfinite(o.ours.value):
        return f"**{v.verdict}**"
    return f"**{v.verdict}** {_md(f'{o.ours.value:.3g}')}"


def reference_section(folder: str | Path, judged: dict[str, list[SceneVerdict]]) -> list[str]:
    """Markdown lines: per preset of ``judged`` (preset -> its verdicts on the records under
    ``folder``), the cell scenes' claims with their own reference beside each other reference
    record of the same law and fibre length (:func:`reference_records`)."""
    folder = Path(folder)
    refs = reference_records(folder)
    ids = rereferenced_ids()
    lines: list[str] = []
    for preset, verdicts in judged.items():
        records = load_records(folder, preset, [*REREFERENCED_SCENES, "macro-calibration", "reference-curve"])
        if not records.get("reference-curve"):
            continue
        own_paths = {p.resolve() for p in folder.glob(f"reference-curve/{preset}/seed-*.json")}
        columns, refused = [], []
        for path, ref in refs:
            if path.resolve() in own_paths or mismatch(records, ref):
                continue                           # the scenes' own, or a reference of another network
            try:
                columns.append((ref, {v.id: v for v in judge_with_reference(records, preset, ref, ids)}))
            except DataError as exc:
                refused.append((ref, str(exc)))    # no box for the preset, or no calibration on it
        if not columns:
            continue
        own = {v.id: v for v in verdicts}
        own_ref = records["reference-curve"][0]
        heads = [f"own: {reference_label(own_ref, short=True)}"] + [reference_label(r, short=True) for r, _ in columns]
        lines += ["", f"### Preset `{preset}`", "",
                  f"The scenes' records of preset `{preset}`, NSIM recomputed against each reference (value: "
                  f"the claim's mean over seeds). Their own: {reference_label(own_ref)}. The others' records: "
                  + "; ".join(f"{reference_label(r)}: `{r.summary.get('command', '')}`" for r, _ in columns) + ".",
                  "", "| claim | " + " | ".join(_md(h) for h in heads) + " |",
                  "|---|" + "---|" * len(heads)]
        for cid in ids:
            cells = [_cell(own[cid])] + [_cell(vs[cid]) for _, vs in columns]
            lines.append(f"| `{cid}` | " + " | ".join(cells) + " |")
        if refused:
            lines += ["", "Not judged against: " + "; ".join(f"{reference_label(r)} ({_md(why)})" for r, why in refused)
                      + "."]
    if not lines:
        return []
    return (["", "## Against other remote references", "",
             "A verdict rests on the remote reference k_nl(F): F_eff is read from it and the factor a is "
             "calibrated against it, and a clamped sphere's strong-regime k_nl falls with its radius. Here the "
             "claims that use NSIM's stress are judged again on the same stored probes, true stresses and macro "
             "box with the reference curve swapped (`nsim verify --scenes --records docs/records "
             "--reference-record FILE`; nothing is re-simulated). A claim whose verdict changes between "
             "columns rests on the reference's size."] + lines)


def result_pages(folder: str | Path) -> dict[str, str]:
    """``{PAGE: markdown}`` for the records under ``folder``."""
    folder = Path(folder)
    lines = ["# The 3D claims: verdicts from stored records", "",
             "Generated by `nsim docs --update` from the records under `docs/records/` "
             "(`nsim verify --scenes --records docs/records` prints the same table). Each claim is computed "
             "per seed from the stored probes, by the probes and regime the paper used (the *selection* "
             "column of `--json`); the interval is Student's t over the seeds (one seed: its own 95 % "
             "interval). A check passes when the whole interval lies on the statement's side, fails when it "
             "lies wholly on the other, and is open otherwise: `holds` needs every check passed, `deviates` "
             "has one failed (its claim's section below then says what the records support), `undecided` has "
             "one open.",
             "", f"Records made at cache epoch {CACHE_EPOCH} or earlier; each preset's table names its runs."]
    judged: dict[str, list[SceneVerdict]] = {}
    for preset in presets_in(folder):
        verdicts = judged[preset] = verdicts_from_records(folder, [preset])
        counts = {k: sum(v.verdict == k for v in verdicts) for k in ("holds", "deviates", "undecided")}
        lines += ["", f"## Preset `{preset}`", "",
                  ", ".join(f"**{n}** {k}" for k, n in counts.items()) + f" of {len(verdicts)}; each "
                  "verdict links to its claim's statement, controls and checks below.", ""]
        lines += verdict_table(verdicts)
        figs = figure_names(preset)
        lines += ["", f"![Fig. 3e from the {preset} records]({figs['fig3e']})",
                  f"![the decays of Fig. 3f and SI Fig. 7e from the {preset} records]({figs['decays']})"]
        lines += ["", "Records:", ""] + _provenance(folder, preset)
    lines += reference_section(folder, judged)
    lines += ["", "## The claims", "",
              "Each claim's statement, the paper's value and what it is judged on; then, per preset, our value, "
              "the controls beside it, each check (passed, failed, or open when the interval holds the bound) "
              "and what the records support.", ""]
    lines += claim_sections([v for vs in judged.values() for v in vs]) if judged else \
        [f"- `{c.id}` ({_md(', '.join(c.scenes))}): {_md(c.selection)}" for c in REGISTRY.values()]
    return {PAGE: "\n".join(lines).rstrip() + "\n"}
