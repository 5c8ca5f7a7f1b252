"""``nsim bench [SUITE ...] [--quick] [--out DIR]``: run benchmark suites and regenerate their pages."""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

from ..errors import NsimError

__all__ = ["register"]


def register(sub) -> None:
    p = sub.add_parser("bench", help="run benchmark suites; write JSON, charts and docs/benchmarks pages",
                       description="Run the named benchmark suites (default: all installed), record machine, "
                                   "versions, load and command, and write SUITE.json, SUITE.md, charts and "
                                   "index.md into --out (default docs/benchmarks, docs/benchmarks/quick "
                                   "with --quick).")
    p.add_argument("suites", nargs="*", metavar="SUITE", help="suites to run (see --list); default all")
    p.add_argument("--quick", action="store_true", help="small sizes: all suites in a few minutes")
    p.add_argument("--out", type=Path, help="output folder")
    p.add_argument("--list", action="store_true", help="list the installed suites and exit")
    p.add_argument("--json", action="store_true", help="print the run records as JSON")
    p.set_defaults(handler=_bench)


def _bench(args: argparse.Namespace) -> int:
    from . import run_suite, suites, write_index
    known = suites()
    if args.list:
        if args.suites or args.quick or args.out or args.json:
            raise NsimError("--list takes no suites and no other option")
        for s in known.values():
            print(f"{s.name:10s} {s.title}: {s.description}")
        return 0
    unknown = [s for s in args.suites if s not in known]
    if unknown:
        raise NsimError(f"unknown suite(s) {', '.join(unknown)}; installed: {', '.join(known)}")
    chosen = list(dict.fromkeys(args.suites)) or list(known)
    out = args.out or Path("docs/benchmarks/quick" if args.quick else "docs/benchmarks")
    if out.exists() and not out.is_dir():
        raise NsimError(f"--out {out} exists and is not a folder")
    command = "nsim " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:2] == ["bench"] else \
        "nsim bench " + " ".join([*chosen, *(["--quick"] if args.quick else []), "--out", str(out)])
    t0 = time.perf_counter()
    records, failed = [], []
    for name in chosen:
        print(f"bench {name} ...", file=sys.stderr, flush=True)
        try:
            rec = run_suite(known[name], quick=args.quick, out=out, command=command)
        except NsimError as exc:      # one suite's failure does not lose the others
            print(f"bench {name}: failed: {exc}", file=sys.stderr, flush=True)
            failed.append({"suite": name, "error": f"{type(exc).__name__}: {exc}"})
            continue
        records.append(rec)
        print(f"bench {name}: {rec['wall_s']:.1f} s, load {rec['load_after']}, wrote {out / (name + '.md')}",
              file=sys.stderr, flush=True)
    index = write_index(out, command)
    if args.json:
        from ..cli import dump_json
        dump_json({"out": str(out), "wall_s": round(time.perf_counter() - t0, 1), "records": records,
                   "failed": failed})
    else:
        for rec in records:
            print(f"{rec['suite']:10s} {rec['wall_s']:7.1f} s  {out / (rec['suite'] + '.json')}")
        for f in failed:
            print(f"{f['suite']:10s} FAILED  {f['error']}")
        print(f"total {time.perf_counter() - t0:.1f} s; index {index}")
    return 1 if failed else 0
