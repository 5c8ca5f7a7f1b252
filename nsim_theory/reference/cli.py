"""``nsim reference export | check | generate``: the face of :mod:`nsim_theory.reference`."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from ..errors import NsimError

__all__ = ["register"]


def register(sub) -> None:
    p = sub.add_parser("reference", help="reference data for other NSIM implementations (export, check, generate)",
                       description="Versioned reference values (F_eff chains at 30 digits, weak-regime series, "
                                   "strong-regime limits, small lattice cases) with a JSON Schema.")
    acts = p.add_subparsers(dest="reference_command", metavar="ACTION")
    ex = acts.add_parser("export", help="write the shipped reference file and its JSON Schema to DIR")
    ex.add_argument("dir", type=Path, metavar="DIR")
    ex.set_defaults(handler=_export)
    ch = acts.add_parser("check", help="compare another implementation's outputs (same schema) with the reference",
                         description="Print PASS/FAIL per case with the worst error and its tolerance; exit 1 "
                                     "if any case fails (or none was compared), 2 if FILE is malformed.")
    ch.add_argument("file", type=Path, metavar="FILE")
    ch.add_argument("--reference", type=Path, metavar="REF", help="compare with this reference file "
                                                                   "instead of the shipped one")
    ch.add_argument("--rtol", type=float, help="replace every relative tolerance (F_eff, series, limits, energy, "
                                               "k_lin); absolute ones stay")
    ch.add_argument("--atol", type=float, help="replace every absolute tolerance (the local stresses); relative "
                                               "ones stay")
    ch.add_argument("--json", action="store_true", help="print the per-case results as JSON")
    ch.add_argument("--failures-only", action="store_true", help="print only the failing cases and the summary")
    ch.set_defaults(handler=_check)
    ge = acts.add_parser("generate", help="recompute every case (cross-checked) and write a reference file",
                         description="Recompute the reference from the installed providers; every F_eff value "
                                     "is cross-checked by an independent mpmath route. Regenerate the shipped "
                                     "file with: nsim reference generate --out nsim_theory/reference/data/"
                                     "nsim-reference-v1.json")
    ge.add_argument("--out", type=Path, required=True, metavar="FILE")
    ge.add_argument("--provider", action="append", metavar="NAME", help="only this provider (repeatable)")
    ge.add_argument("--quick", action="store_true", help="fewer stresses and series (a smoke test, not for shipping)")
    ge.set_defaults(handler=_generate)
    p.set_defaults(handler=lambda args: (p.print_help(), 2)[1])


def _export(args: argparse.Namespace) -> int:
    from ..atomic import write_atomic
    from .document import FILE_NAME, SCHEMA_FILE, data_path, schema
    import json
    if args.dir.exists() and not args.dir.is_dir():
        raise NsimError(f"{args.dir} exists and is not a folder")
    data = write_atomic(args.dir / FILE_NAME, data_path().read_bytes())
    sch = write_atomic(args.dir / SCHEMA_FILE, json.dumps(schema(), indent=2) + "\n")
    print(f"wrote {data} and {sch}")
    return 0


def _check(args: argparse.Namespace) -> int:
    from ..cli import dump_json
    from .compare import check
    from .document import load, read
    for flag, value in (("--rtol", args.rtol), ("--atol", args.atol)):
        if value is not None and not value >= 0:
            raise NsimError(f"{flag} must be >= 0, got {value}")
    if args.json and args.failures_only:
        raise NsimError("--json and --failures-only are exclusive (the JSON lists every case)")
    candidate = read(args.file)
    reference = read(args.reference) if args.reference else load()
    report = check(candidate, reference, rtol=args.rtol, atol=args.atol)
    if args.json:
        dump_json({"success": report.success, "summary": report.summary(),
                   "cases": [r.__dict__ | {"failures": list(r.failures)} for r in report.results]})
    else:
        for r in report.results:
            if not args.failures_only or r.status == "fail":
                print(r.line())
        print(report.summary() + ("" if report.passed or report.failed else " (no case of the reference "
                                                                             "is in the file)"))
    return 0 if report.success else 1


def _generate(args: argparse.Namespace) -> int:
    from ..atomic import write_atomic
    from .document import dumps
    from .providers import generate
    command = "nsim " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    tty = sys.stderr.isatty()
    doc = generate(args.provider, quick=args.quick, command=command,
                   progress=(lambda s: print(f"  {s}", file=sys.stderr, flush=True)) if tty else None)
    path = write_atomic(args.out, dumps(doc))
    print(f"wrote {path}: {len(doc['cases'])} cases in {doc['generator']['seconds']} s")
    return 0
