"""The ``nsim`` command: one entry point that assembles every package's subcommands.

Subcommands register themselves through the ``nsim.commands`` entry-point group
(see pyproject.toml): each entry is a function ``register(subparsers)`` that adds a
parser and sets ``handler=callable(args) -> int``. So ``nsim_theory`` never imports
``lattice``, and a package that is not importable simply contributes no command.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import re
import shlex
import sys
from pathlib import Path
from importlib.metadata import entry_points
from typing import Sequence

from .errors import NsimError

__all__ = ["main", "build_parser"]


#: Exit status of ``nsim`` (README, "Command line"): 0 done, 1 a check ran and failed,
#: 2 bad input (one line on stderr), 130 interrupted, 141 stdout closed early (``| head``).
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_BROKEN_PIPE = 0, 1, 2, 130, 141


#: what argparse must read as a negative number, not an option: every float literal
#: (``-1e5``, ``-inf``, ``-nan``; argparse's own rule knows only ``-5`` and ``-.5``)
NEGATIVE_NUMBER = re.compile(r"^-(?:(?:\d+\.?\d*|\.\d+)(?:e[+-]?\d+)?|inf(?:inity)?|nan)$", re.IGNORECASE)


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (and exit 2), like every other bad input, and
    ``--sigma 1 -1e5`` passes ``-1e5`` as a value (to be refused as a stress, not as an option)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = NEGATIVE_NUMBER

    def error(self, message: str):
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="nsim", description="Check and apply Nonlinear Stress Inference Microscopy (NSIM).")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for ep in sorted(entry_points(group="nsim.commands"), key=lambda e: e.name):
        try:
            register = ep.load()
        except ImportError:  # a package of the distribution that is not importable here
            continue
        register(sub)
    return parser


_COMMAND_LINE = "nsim"


def command_line() -> str:
    """The ``nsim`` command line being run (what ``main`` parsed, not ``sys.argv``), for result files."""
    return _COMMAND_LINE


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``nsim``; return the exit status (``EXIT_*``: 0 ok, 1 a check failed, 2 bad input)."""
    parser = build_parser()
    try:
        words = sys.argv[1:] if argv is None else list(argv)
        args = parser.parse_args(_glue_negative_values(words))
    except SystemExit as exc:           # --help (0) or a usage error (2, one line already printed)
        return int(exc.code or 0)
    global _COMMAND_LINE
    _COMMAND_LINE = "nsim " + " ".join(shlex.quote(w) for w in words)
    if getattr(args, "handler", None) is None:
        parser.print_help()
        return EXIT_BAD_INPUT
    try:
        code = int(args.handler(args) or 0)
        sys.stdout.flush()              # a closed pipe shows here, not at interpreter exit
        return code
    except NsimError as exc:
        print(f"nsim {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"nsim {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # the reader (e.g. `head`) has gone: say nothing more, and keep the interpreter's
        # final flush from raising again (the recipe of Python's signal documentation)
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError):  # stdout without a file descriptor (captured)
            pass
        return EXIT_BROKEN_PIPE


#: options whose value may start with "-" (a domain "-inf,1"), which argparse would take for an option
_NEGATIVE_VALUED = ("--domain",)


def _glue_negative_values(argv: list[str]) -> list[str]:
    """``--domain -1,1`` -> ``--domain=-1,1``, so argparse reads the value as a value."""
    out: list[str] = []
    it = iter(argv)
    for a in it:
        if a in _NEGATIVE_VALUED:
            nxt = next(it, None)
            if nxt is not None and nxt.startswith("-") and nxt[1:2] not in ("-", ""):
                out.append(f"{a}={nxt}")
                continue
            out.append(a)
            if nxt is not None:
                out.append(nxt)
            continue
        out.append(a)
    return out


def dump_json(obj: object) -> None:
    """Print ``obj`` as JSON (the one way every subcommand writes --json)."""
    json.dump(obj, sys.stdout, indent=2, default=str)
    sys.stdout.write("\n")


def parse_params(pairs: Sequence[str] | None) -> dict[str, float]:
    """``["mu=50", "n=3"]`` -> ``{"mu": 50.0, "n": 3.0}`` with an error naming the bad pair; a value
    float64 cannot carry (``1e400``, ``1e-400``, which ``float`` would make inf or 0) is refused."""
    from .magnitudes import number_text_problem, short
    out: dict[str, float] = {}
    for pair in pairs or ():
        name, sep, value = pair.partition("=")
        try:
            if not sep or not name.strip():
                raise ValueError
            out[name.strip()] = float(value)
        except ValueError:
            raise NsimError(f"--param expects NAME=VALUE with a number, got {short(pair)!r}") from None
        problem = number_text_problem(value)
        if problem:
            raise NsimError(f"--param {short(name.strip(), 40)}: {problem}")
    return out


def parse_order(text: str, flag: str):
    """A weak-series order such as ``"5/2"`` as a sympy Rational in (0, 12], or an NsimError naming ``flag``."""
    import sympy as sp
    try:
        order = sp.Rational(text)
    except (TypeError, ValueError, SyntaxError):
        raise NsimError(f"{flag} expects a rational number such as 5/2, got {text!r}") from None
    if not 0 < order <= 12:
        raise NsimError(f"{flag} must lie in (0, 12], got {text}")
    return order


# ============================================================================ subcommands
def _law_from_args(args: argparse.Namespace):
    from .laws import Law
    return Law(args.law, domain=domain_from_args(args), **parse_params(args.param))


DOMAIN_HELP = ("open interval LO,HI of extensions where the law is used (inf allowed, e.g. -inf,1); "
               "default: the natural domain of f (the largest interval around 0 where it is real, "
               "finite and continuous)")


def domain_from_args(args: argparse.Namespace) -> tuple[float, float] | None:
    """``--domain LO,HI`` as a pair of floats, or None when not given."""
    text = getattr(args, "domain", None)
    if text is None:
        return None
    from .domain import parse_domain
    return parse_domain(text)


def _stress_strings(values: Sequence[str]) -> list[str]:
    for v in values:
        try:
            float(v)
        except ValueError:
            raise NsimError(f"--sigma expects numbers, got {v!r}") from None
    return list(values)


def _float64_stresses(values: Sequence[str], exact_hint: str):
    """The stresses as float64, refusing those float64 cannot hold (1e400 would silently become inf)."""
    import numpy as np
    out = np.array([float(v) for v in values])
    for v, x in zip(values, out):
        if np.isinf(x) and v.strip().lstrip("+-").lower() in ("inf", "infinity"):
            raise NsimError(f"--sigma {v} is not a stress: give a finite number")
        if np.isinf(x):
            raise NsimError(f"--sigma {v} is beyond float64 (largest 1.8e308); {exact_hint}")
    return out


def register_verify(sub) -> None:
    p = sub.add_parser("verify", help="check every numbered equation and claim of SI §4 and Eq. 1",
                       description="Derive each equation of SI §4 (Eqs. 3-38), its prose claims and "
                                   "main-text Eq. 1, and test each against mpmath; print the verdicts.")
    p.add_argument("--json", action="store_true", help="emit a JSON list of claim objects")
    p.add_argument("--id", action="append", metavar="ID", help="check only this claim (repeatable)")
    p.add_argument("--markdown", metavar="PATH", help="also write the derivation document (e.g. docs/claims.md)")
    g = p.add_argument_group("the 3D claims (SI §2-3, Fig. 3; from the lattice package)")
    g.add_argument("--scenes", action="store_true",
                   help="also judge the 3D claims, beside the SI §4 table (--scenes-only: those alone)")
    g.add_argument("--scenes-only", action="store_true", help="judge only the 3D claims")
    g.add_argument("--records", type=Path, metavar="DIR",
                   help="judge the scene records stored under DIR (e.g. docs/records; seconds), every preset "
                        "there unless --preset; without it the scenes run now")
    g.add_argument("--preset", choices=["paper", "default", "quick"], default=None,
                   help="with --records: only this preset; without: the preset to run (default quick)")
    g.add_argument("--seeds", type=int, nargs="+", default=[0, 1], metavar="S",
                   help="the seeds to run when the scenes run now (default 0 1)")
    g.add_argument("--write-records", type=Path, metavar="DIR",
                   help="when the scenes run now, keep their records in DIR (to judge again with --records)")
    g.add_argument("--reference-record", type=Path, metavar="FILE",
                   help="with --records: judge the cell scenes' claims again with NSIM against this remote "
                        "reference (a reference-curve record, ROOT/reference-curve/PRESET/seed-S.json, e.g. one "
                        "of another radius), printed after the scenes' own verdicts")
    p.set_defaults(handler=_verify)


SCENE_VERDICTS_GROUP = "nsim.scene_verdicts"


def scene_verdict_providers() -> list:
    """The installed providers of 3D claims (entry point group ``nsim.scene_verdicts``)."""
    return [ep.load() for ep in sorted(entry_points(group=SCENE_VERDICTS_GROUP), key=lambda e: e.name)]


def _verify_scenes(args: argparse.Namespace, ids: list[str]) -> list:
    providers = scene_verdict_providers()
    if not providers:
        raise NsimError("--scenes: no 3D claims are installed (the lattice package registers them; "
                        "pip install the project, not only nsim_theory)")
    if args.records is not None and not args.records.is_dir():
        raise NsimError(f"--records {args.records}: not a folder")
    if args.records is not None and args.write_records is not None:
        raise NsimError("--write-records keeps the records of scenes run now; with --records nothing runs")
    if args.reference_record is not None and args.records is None:
        raise NsimError("--reference-record re-judges stored records: add --records DIR")
    if args.reference_record is not None and not args.reference_record.is_file():
        raise NsimError(f"--reference-record {args.reference_record}: no such file")
    unknown = [i for i in ids if not any(i in prov.ids for prov in providers)]
    if unknown:
        raise NsimError(f"unknown claim id(s) {', '.join(unknown)}; 3D claims: "
                        + ", ".join(i for prov in providers for i in prov.ids))
    out = []
    for prov in providers:
        mine = [i for i in ids if i in prov.ids]
        if ids and not mine:
            continue
        extra = {"reference": args.reference_record} if args.reference_record is not None else {}
        out += prov.verify(records=args.records, preset=args.preset, seeds=args.seeds, ids=mine or None,
                           command=command_line(), write_records=args.write_records,
                           progress=lambda what: print(f"running {what}", file=sys.stderr), **extra)
    return out


def _print_scene_verdicts(verdicts: list) -> None:
    width = max([len(v.id) for v in verdicts] + [5])
    for reference, group in itertools.groupby(verdicts, key=lambda v: getattr(v, "reference", None)):
        title = "" if reference is None else f" (NSIM against the reference {reference})"
        print(f"\n{'3D claim':{width}}  {'preset':7}  {'verdict':9}  evidence{title}")
        for v in group:
            print(f"{v.id:{width}}  {v.preset:7}  {v.verdict:9}  {v.evidence}")
            if v.correct_form:
                print(f"{'':{width}}  {'':7}  {'':9}  what holds: {v.correct_form}")
    counts = {k: sum(v.verdict == k for v in verdicts) for k in ("holds", "deviates", "undecided")}
    print("\n" + ", ".join(f"{n} {k}" for k, n in counts.items()) + f" ({len(verdicts)} 3D verdicts)")


def _verify(args: argparse.Namespace) -> int:
    from .claims import REGISTRY, verify
    scenes = args.scenes or args.scenes_only
    if not scenes and (args.records is not None or args.preset is not None or args.write_records is not None
                       or args.reference_record is not None):
        raise NsimError("--records, --preset, --write-records and --reference-record judge the 3D claims: add "
                        "--scenes (or --scenes-only)")
    ids4 = [i for i in args.id if i in REGISTRY] if args.id else None
    ids3 = [i for i in args.id or () if i not in REGISTRY]
    if ids3 and not scenes:
        raise NsimError(f"unknown claim id(s) {ids3}; known: {', '.join(REGISTRY)} (3D claims need --scenes)")
    if args.scenes_only or (args.id and not ids4):
        found = _verify_scenes(args, ids3)
        if args.json:
            dump_json([v.as_dict() for v in found])
        else:
            _print_scene_verdicts(found)
        return 0
    scene_verdicts = _verify_scenes(args, ids3) if scenes else []
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - tqdm is a dependency
        tqdm = None
    ids = ids4 or list(REGISTRY)
    bar = tqdm(total=len(ids), desc="claims", unit="claim", file=sys.stderr,
               disable=not sys.stderr.isatty()) if tqdm else None
    try:
        results = verify(ids, progress=(lambda v: bar.update(1)) if bar else None)
    except KeyError as exc:
        raise NsimError(str(exc.args[0])) from None
    finally:
        if bar:
            bar.close()
    if args.markdown:
        from .atomic import write_atomic
        from .report import claims_markdown
        command = "nsim verify --markdown " + args.markdown + "".join(f" --id {i}" for i in args.id or ())
        write_atomic(args.markdown, claims_markdown(results, command))
    if args.json:
        dump_json([v.as_dict() for v in results] + [v.as_dict() for v in scene_verdicts])
        return 0
    width = max(len(v.id) for v in results)
    print(f"{'claim':{width}}  {'verdict':9}  evidence")
    for v in results:
        print(f"{v.id:{width}}  {v.verdict:9}  {v.evidence}")
        if v.correct_form:
            print(f"{'':{width}}  {'':9}  correct form: {v.correct_form}")
    counts = {k: sum(v.verdict == k for v in results) for k in ("holds", "corrected", "fails", "undecided")}
    print("\n" + ", ".join(f"{n} {k}" for k, n in counts.items()) + f" ({len(results)} claims)")
    if scene_verdicts:
        _print_scene_verdicts(scene_verdicts)
    return 0


def register_feff(sub) -> None:
    p = sub.add_parser("feff", help="evaluate F_eff(sigma) for a law",
                       description="Evaluate the effective force F_eff(sigma) (SI Eq. 15) with k_lin and x_eff.")
    p.add_argument("law", help="catalog name (exponential, wlc, ...) or an expression in x")
    p.add_argument("--param", action="append", metavar="NAME=VALUE", help="a law parameter (repeatable)")
    p.add_argument("--sigma", nargs="+", required=True, metavar="S", help="stresses to evaluate")
    p.add_argument("--digits", type=int, help="evaluate with mpmath to this many significant digits")
    p.add_argument("--domain", metavar="LO,HI", help=DOMAIN_HELP)
    p.add_argument("--json", action="store_true", help="emit a JSON list of {sigma, feff, k_lin, x_eff}")
    p.set_defaults(handler=_feff)


def _feff(args: argparse.Namespace) -> int:
    law = _law_from_args(args)
    sigmas = _stress_strings(args.sigma)
    if args.digits is not None:
        import mpmath
        from .exact import feff_exact
        if args.digits < 1:
            raise NsimError(f"--digits must be a positive integer, got {args.digits}")
        rows = []
        for s in sigmas:
            p = feff_exact(law, s, args.digits)
            with mpmath.workdps(args.digits):
                rows.append({k: mpmath.nstr(getattr(p, k), args.digits, strip_zeros=False)
                             for k in ("sigma", "feff", "k_lin", "x_eff")})
    else:
        import numpy as np
        from .exact import feff_exact
        from .numeric import LOW_ACCURACY, OK, STATUS_MESSAGES, evaluate
        res = evaluate(law, _float64_stresses(sigmas, "--digits N evaluates it exactly"), errors="flag",
                       estimate_error=True)
        bad = np.flatnonzero((res.status != OK) & (res.status != LOW_ACCURACY))
        if bad.size:
            i = int(bad[0])
            more = f" (and {bad.size - 1} more of the {len(sigmas)} stresses)" if bad.size > 1 else ""
            raise NsimError(f"{law.name}: sigma = {sigmas[i]}: {STATUS_MESSAGES[int(res.status[i])]}{more}")
        rows = [{"sigma": float(res.sigma[i]), "feff": float(res.feff[i]), "k_lin": float(res.k_lin[i]),
                 "x_eff": float(res.x_eff[i])} for i in range(len(sigmas))]
        for i in np.flatnonzero(res.status == LOW_ACCURACY):    # 16 digits printed must be 16 digits had
            p = feff_exact(law, sigmas[i], 17)
            rows[i].update({k: float(getattr(p, k)) for k in ("feff", "k_lin", "x_eff")})
    if args.json:
        dump_json(rows)
        return 0
    print(f"# {law!r}")
    print(f"{'sigma':>24} {'F_eff':>24} {'k_lin':>24} {'x_eff':>24}")
    for r in rows:
        print(" ".join(f"{r[k] if isinstance(r[k], str) else format(r[k], '.16g'):>24}"
                       for k in ("sigma", "feff", "k_lin", "x_eff")))
    return 0


def register_series(sub) -> None:
    p = sub.add_parser("series", help="weak-regime series of F_eff",
                       description="Derive the weak-regime (Puiseux) series of F_eff(sigma) with exact coefficients.")
    p.add_argument("law", help="catalog name, expression in x, or 'general' (SI Eq. 17 with symbols a2, a3, ...)")
    p.add_argument("--order", required=True, help="highest power of sigma to keep, e.g. 5/2 or 2.5")
    p.add_argument("--param", action="append", metavar="NAME=VALUE", help="a law parameter (repeatable)")
    p.add_argument("--json", action="store_true", help='emit [{"power": "1/2", "coefficient": "..."}, ...]')
    p.add_argument("--domain", metavar="LO,HI", help=DOMAIN_HELP)
    p.set_defaults(handler=_series)


def _series(args: argparse.Namespace) -> int:
    from .symbolic import weak_series
    order = parse_order(args.order, "--order")
    if args.law == "general":
        if args.param:
            raise NsimError("the general law has symbolic coefficients; --param does not apply")
        if args.domain is not None:
            raise NsimError("the general law is a power series at 0; --domain does not apply")
        terms = weak_series(None, order)
        label = "general law x + a2/2 x^2 + a3/3 x^3 + ... (a2, a3 > 0)"
    else:
        law = _law_from_args(args)
        terms = weak_series(law, order)
        label = repr(law)
    if args.json:
        dump_json([t.as_dict() for t in terms])
        return 0
    print(f"# F_eff(sigma) for the {label}, through sigma^{order}")
    for t in terms:
        print(f"  sigma^({t.power}) * {t.coefficient}")
    return 0


def register_strong(sub) -> None:
    p = sub.add_parser("strong", help="strong-regime constants of a law (c, q, alpha, b, S)",
                       description="Derive the strong-regime asymptotics of SI §4.3.2 for a law: c from "
                                   "lim f(-x)/f(x) = -c, q = (1+c)/2, alpha = lim f'^2/(f f''), "
                                   "b = q^(1-alpha) = lim F_eff/sigma, A = lim S(k)/k^alpha, and S(k), "
                                   "S~(k) in closed form where sympy finds one; --sigma also evaluates "
                                   "F_eff/sigma (float64 route) to show how fast it approaches b.")
    p.add_argument("law", help="catalog name or an expression in x")
    p.add_argument("--param", action="append", metavar="NAME=VALUE", help="a law parameter (repeatable)")
    p.add_argument("--domain", metavar="LO,HI", help=DOMAIN_HELP)
    p.add_argument("--sigma", nargs="+", metavar="S", help="also evaluate F_eff/sigma at these stresses")
    p.add_argument("--seconds", type=float, default=30.0,
                   help="time limit of the symbolic limits, in CPU seconds (default 30)")
    p.add_argument("--json", action="store_true", help="emit one JSON object")
    p.set_defaults(handler=_strong)


def _strong(args: argparse.Namespace) -> int:
    from .symbolic import strong_regime
    if not args.seconds > 0:
        raise NsimError(f"--seconds must be positive, got {args.seconds}")
    law = _law_from_args(args)
    sigmas = _stress_strings(args.sigma) if args.sigma else []
    try:
        st = strong_regime(law, seconds=args.seconds)
    except TimeoutError:
        raise NsimError(f"the strong-regime limits of {law.f} did not finish within {args.seconds:g} s "
                        "(raise --seconds)") from None
    out = {"law": str(law.f), "domain": list(law.domain), "x_inf": str(st.x_inf),
           "stiffness_diverges": st.stiffness_diverges,
           **{k: (None if getattr(st, k) is None else str(getattr(st, k)))
              for k in ("c", "q", "alpha", "b", "A", "S", "S_odd")},
           "power_law": st.power_law, "notes": list(st.notes)}
    if sigmas:
        import numpy as np
        from .numeric import OK, STATUS_MESSAGES, evaluate
        res = evaluate(law, _float64_stresses(sigmas, "the ratio's limit there is b above"), errors="flag")
        out["ratio"] = []
        for s, ratio, status in zip(res.sigma, res.ratio, res.status):
            flag = None if status == OK else STATUS_MESSAGES[int(status)]
            if flag is None and not np.isfinite(ratio):     # sigma = 0 where F_eff ~ sqrt(sigma)
                flag = "F_eff/sigma diverges as sigma -> 0 (F_eff ~ sqrt(sigma))"
            out["ratio"].append({"sigma": float(s), "feff_over_sigma": float(ratio) if flag is None else None,
                                 "flag": flag})
    if args.json:
        dump_json(out)
        return 0
    print(f"# {law!r}: strongly nonlinear regime (SI §4.3.2), x -> {st.x_inf}")
    labels = {"stiffness_diverges": "f' diverges (Eq. 24)", "c": "c   (f(-x)/f(x) -> -c)",
              "q": "q   = (1+c)/2", "alpha": "alpha = lim f'^2/(f f'')", "b": "b   = q^(1-alpha)",
              "A": "A   = lim S(k)/k^alpha", "S": "S(k)", "S_odd": "S~(k)"}
    for key, label in labels.items():
        value = out[key]
        print(f"  {label:28} {'(no closed form found)' if value is None and key.startswith('S') else value}")
    for note in st.notes:
        print(f"  note: {note}")
    for r in out.get("ratio", ()):
        value = "-" if r["feff_over_sigma"] is None else f"{r['feff_over_sigma']:.12g}"
        print(f"  F_eff/sigma at sigma = {r['sigma']:<10g} {value}" + (f"  ({r['flag']})" if r["flag"] else ""))
    return 0


def register_laws(sub) -> None:
    p = sub.add_parser("laws", help="list the catalog of force-extension laws",
                       description="List the catalog laws with their strong-regime constants c, q, alpha, b.")
    p.add_argument("--json", action="store_true", help="emit a JSON list")
    p.set_defaults(handler=_laws)


def _laws(args: argparse.Namespace) -> int:
    from .report import laws_table
    rows = laws_table()
    if args.json:
        dump_json(rows)
        return 0
    print(f"{'name':18} {'alpha':>6} {'q':>4} {'b':>14}  f(x)")
    for r in rows:
        print(f"{r['name']:18} {r['alpha']:>6} {r['q']:>4} {r['b']:>14}  {r['f']}")
    return 0


def register_report(sub) -> None:
    p = sub.add_parser("report", help="regenerate the derivation documents in docs/",
                       description="Write docs/claims.md (the verdicts) and docs/feff_ratio.png "
                                   "(F_eff/sigma of the catalog laws with both asymptotes).")
    p.add_argument("--out", default="docs", help="output folder (default: docs)")
    p.set_defaults(handler=_report)


def _report(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .claims import verify
    from .atomic import write_atomic
    from .report import claims_markdown, ratio_curves, ratio_figure
    out = Path(args.out)
    md = write_atomic(out / "claims.md", claims_markdown(verify(), f"nsim report --out {args.out}"))
    png = ratio_figure(out / "feff_ratio.png", ratio_curves())
    from .report import strong_rates, strong_rates_figure, strong_rates_markdown
    rates = strong_rates()
    rate_md = write_atomic(out / "strong_regime.md", strong_rates_markdown(rates, f"nsim report --out {args.out}"))
    rate_png = strong_rates_figure(out / "strong_rate.png", rates)
    print(f"wrote {md}, {png}, {rate_md} and {rate_png}")
    return 0
