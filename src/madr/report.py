"""One self-contained HTML page about a run (``madr report``): figures embedded as PNG data, no network.

The page holds what the run directory holds: the run's facts (``summary.json``, the newest checkpoint), the
commands that made its files (``commands.jsonl``, which the command line appends to), the config, training
curves, the BRT panels and metrics against a grid if one is given, and every result found in the run:
certificates (``*/verify.json``), refinement (``refine.json``), filter evaluations (``*/filter.json``),
safety rates (``safety.json``), matchups (``*/capture_rate.json``) and exports (``*/manifest.json``).
Nothing is recomputed except the training curves and, with a grid, the BRT comparison.

``write_report`` writes the page (atomically); its errors are ``ValueError``s whose message starts with the
parameter at fault (``grid: ...``).
"""
from __future__ import annotations

import base64
import html
import json
import tempfile
import time
from pathlib import Path

from madr import __version__

COMMANDS = "commands.jsonl"
STYLE = """
body { font-family: system-ui, sans-serif; max-width: 1100px; margin: 2em auto; padding: 0 1em; color: #222; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ccc; padding-bottom: .2em; margin-top: 2em; }
table { border-collapse: collapse; margin: .6em 0; font-size: .92em; }
td, th { border: 1px solid #ccc; padding: .25em .6em; text-align: left; vertical-align: top; }
th { background: #f3f3f3; } img { max-width: 100%; border: 1px solid #ddd; margin: .4em 0; }
pre, code { background: #f6f6f6; font-size: .88em; } pre { padding: .6em; overflow-x: auto; }
.muted { color: #777; } .guarantee { background: #eef6ee; padding: .6em; border-left: 4px solid #5a5; }
"""


def record_command(run_dir: Path, argv: list[str], code: int) -> None:
    """Append the command line that wrote into ``run_dir`` to its ``commands.jsonl`` (the report lists them)."""
    import shlex

    from madr.files import atomic_write_text

    path = Path(run_dir) / COMMANDS
    old = path.read_text(errors="replace") if path.is_file() else ""
    line = json.dumps({"time": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "command": "madr " + shlex.join(argv),
                       "exit_code": code, "madr_version": __version__})
    atomic_write_text(path, old + line + "\n")


# ----- HTML pieces ------------------------------------------------------------------------------------------
def _e(x) -> str:
    return html.escape(str(x))


def _table(rows: list[list], header: list[str] | None = None) -> str:
    out = ["<table>"]
    if header:
        out.append("<tr>" + "".join(f"<th>{_e(h)}</th>" for h in header) + "</tr>")
    for r in rows:
        out.append("<tr>" + "".join(f"<td>{_e(c)}</td>" for c in r) + "</tr>")
    return "\n".join(out + ["</table>"])


def _markdown_table(text: str) -> str:
    """A markdown pipe table (as madr prints them) as HTML; other lines as paragraphs."""
    lines = [l for l in text.strip().splitlines() if l.strip()]
    cells = [[c.strip() for c in l.strip().strip("|").split("|")] for l in lines if l.lstrip().startswith("|")]
    cells = [r for r in cells if not all(set(c) <= set("-: ") for c in r)]
    if not cells:
        return f"<pre>{_e(text)}</pre>"
    return _table(cells[1:], cells[0])


def _image(path: Path, alt: str) -> str:
    data = base64.b64encode(Path(path).read_bytes()).decode()
    return f'<img alt="{_e(alt)}" src="data:image/png;base64,{data}">'


def _fmt(v, digits: int = 4) -> str:
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return "" if v is None else str(v)


def _read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None


def _found(run_dir: Path, name: str) -> list[Path]:
    """``name`` in the run directory and in its subdirectories (one level), sorted."""
    return sorted([p for p in [run_dir / name] if p.is_file()] + list(run_dir.glob(f"*/{name}")))


# ----- sections -----------------------------------------------------------------------------------------------
def _facts(run_dir: Path, trained) -> str:
    summary = _read_json(run_dir / "summary.json") or {}
    cfg = trained.config
    rows = [["system", cfg.system], ["method", cfg.method], ["objective", cfg.objective],
            ["step (newest checkpoint)", trained.step], ["seed", cfg.train.seed],
            ["state", f"{trained.system.state_dim}D: {', '.join(trained.system.state_names)}"],
            ["horizon", f"{trained.system.horizon:g} s"],
            ["wall time", f"{summary['wall_s']:.1f} s" if "wall_s" in summary else "unknown"],
            ["final loss", _fmt(summary.get("final_loss"))], ["backend", trained.meta.get("backend", "")],
            ["madr", trained.meta.get("madr_version", "")]]
    return "<h2 id=run>Run</h2>" + _table(rows)


def _commands(run_dir: Path) -> str:
    from madr.training.writers import read_records

    rows = [[r.get("time", ""), r.get("command", ""), r.get("exit_code", "")] for r in read_records(run_dir / COMMANDS)]
    body = (_table(rows, ["time", "command", "exit code"]) if rows else
            "<p class=muted>No commands recorded: the run was made from Python, or by a madr that did not yet keep "
            "commands.jsonl.</p>")
    return "<h2 id=commands>Commands</h2>" + body


def _config(run_dir: Path) -> str:
    text = (run_dir / "config.yaml").read_text() if (run_dir / "config.yaml").is_file() else "(no config.yaml)"
    return f"<h2 id=config>Config</h2><details><summary>config.yaml</summary><pre>{_e(text)}</pre></details>"


def _training(run_dir: Path, tmp: Path, warn) -> str:
    from madr.plots import plot_training

    refined = _read_json(run_dir / "refine.json")
    if isinstance(refined, dict) and refined.get("source"):
        return (f"<h2 id=training>Training</h2><p class=muted>A refinement of {_e(refined['source'])}: its rounds "
                f"are under Refinement; the training curves are the source run's (madr report on it).</p>")
    try:
        png = plot_training(run_dir, tmp / "training.png")
    except (OSError, ValueError, KeyError) as exc:
        warn(f"training curves not drawn ({exc})")
        return "<h2 id=training>Training</h2><p class=muted>No training curves (metrics.jsonl has no steps).</p>"
    return "<h2 id=training>Training</h2>" + _image(png, "training curves")


def _brt(trained, grid, tmp: Path, warn) -> str:
    from madr.evaluate.brt import brt_metrics
    from madr.plots import plot_brt

    m = brt_metrics(trained, grid)
    rows = [[k, f"{100 * m[k]:.2f}%"] for k in ("grid_unsafe_volume", "learned_unsafe_volume", "false_safe",
                                                "false_unsafe")]
    rows += [[k, f"{m[k]:.4f}"] for k in ("iou", "iou_unsafe")]
    taus = list(grid.taus)
    if len(taus) > 3:  # three stored times: early, middle, the last
        taus = [taus[len(taus) // 3], taus[2 * len(taus) // 3], taus[-1]]
    try:
        pngs = plot_brt(trained, grid, tmp / "brt", taus=taus)
    except ValueError as exc:  # e.g. a system that declares no 2D slices: the metrics without panels
        warn(f"BRT panels not drawn ({exc})")
        pngs = []
    return (f"<h2 id=brt>Against the grid</h2><p>{_e(m['region'])}, time-to-go {m['tau']:g} s, resolution "
            f"{_e(m['resolution'])}</p>" + _table(rows, ["metric", "value"])
            + "".join(_image(p, f"BRT {p.stem}") for p in pngs))


def _certificates(run_dir: Path) -> str:
    parts = []
    for path in _found(run_dir, "verify.json"):
        m = _read_json(path)
        if not isinstance(m, dict) or "delta" not in m:
            continue
        rows = [["certified", m.get("certified")], ["delta", _fmt(m.get("delta"))],
                ["epsilon", _fmt(m.get("epsilon"))], ["beta", _fmt(m.get("beta"))], ["N", m.get("n")],
                ["violations k", m.get("k")], ["controller", m.get("policy")], ["adversary", m.get("adversary")],
                ["tau, dt", f"{_fmt(m.get('tau'))} s, {_fmt(m.get('dt'))} s"], ["seed", m.get("seed")],
                ["certified share of the box" if m.get("certified") else "share of the box above delta (NOT "
                 "certified)", _fmt(m.get("certified_volume"))],
                ["uncorrected share (V >= 0)", _fmt(m.get("uncorrected_volume"))],
                ["step certified", m.get("step", "not recorded")]]
        fig = path.parent / "certified_volume.png"
        parts.append(f"<h3>{_e(path.parent.relative_to(run_dir))}</h3>" + _table(rows)
                     + f"<p class=guarantee>{_e(m.get('guarantee', ''))}</p>"
                     + (_image(fig, "certified volume") if fig.is_file() else ""))
    return "<h2 id=certificates>Certificates</h2>" + ("".join(parts) or "<p class=muted>None (madr verify).</p>")


def _refinement(run_dir: Path) -> str:
    state = _read_json(run_dir / "refine.json")
    if not isinstance(state, dict) or not state.get("history"):
        return ""
    keys = ("round", "delta", "k", "certified_share", "uncorrected_share", "failure_rate", "wall_s")
    rows = [[_fmt(h.get(k)) for k in keys] for h in state["history"]]
    fig = run_dir / "refine.png"
    return ("<h2 id=refinement>Refinement</h2>"
            + f"<p>source {_e(state.get('source', ''))}; selected round {_e(state.get('selected_round'))}; "
              f"stopped: {_e(state.get('stop_reason', ''))}</p>"
            + _table(rows, list(keys)) + (_image(fig, "refinement") if fig.is_file() else ""))


def _filters(run_dir: Path) -> str:
    parts = []
    for path in _found(run_dir, "filter.json"):
        md = path.with_name("filter.md")
        fig = path.with_name("filter_games.png")
        parts.append(f"<h3>{_e(path.parent.relative_to(run_dir))}</h3>"
                     + (_markdown_table(md.read_text()) if md.is_file() else "")
                     + (_image(fig, "filtered games") if fig.is_file() else ""))
    return ("<h2 id=filters>Safety filters</h2>" + "".join(parts)) if parts else ""


def _safety(run_dir: Path) -> str:
    m = _read_json(run_dir / "safety.json")
    if not isinstance(m, dict):
        return ""
    rows = [[k, _fmt(v)] for k, v in m.items() if not isinstance(v, (dict, list)) and k != "histogram"]
    fig = run_dir / "cost_error.png"
    return ("<h2 id=safety>Safe rate</h2>" + _table(rows, ["metric", "value"])
            + (_image(fig, "cost error") if fig.is_file() else ""))


def _matchups(run_dir: Path) -> str:
    parts = []
    for path in _found(run_dir, "capture_rate.md"):
        fig = path.with_name("capture_rate.png")
        parts.append(f"<h3>{_e(path.parent.relative_to(run_dir))}</h3>" + _markdown_table(path.read_text())
                     + (_image(fig, "capture rate") if fig.is_file() else ""))
    return ("<h2 id=matchups>Matchups (capture rate, %)</h2>" + "".join(parts)) if parts else ""


def _exports(run_dir: Path) -> str:
    rows = []
    for path in _found(run_dir, "manifest.json"):
        m = _read_json(path)
        if isinstance(m, dict) and m.get("format") == "madr-export":
            cert = m.get("certificate")
            rows.append([str(path.parent.relative_to(run_dir)), m["run"]["step"], ", ".join(m["functions"]),
                         f"delta {cert['delta']:.4g}" if cert else "none"])
    return ("<h2 id=exports>Exports</h2>" + _table(rows, ["directory", "step", "functions", "certificate"])) if rows else ""


# ----- the page -----------------------------------------------------------------------------------------------
def build_report(run_dir, trained, grid=None, warn=lambda m: None) -> str:
    """The report page's HTML for the run at ``run_dir`` (``trained``: its loaded value or agent)."""
    run_dir = Path(run_dir)
    with tempfile.TemporaryDirectory(prefix="madr-report-") as tmp:
        tmp = Path(tmp)
        sections = [_facts(run_dir, trained), _commands(run_dir), _config(run_dir), _training(run_dir, tmp, warn)]
        if grid is not None:
            sections.append(_brt(trained, grid, tmp, warn))
        sections += [_certificates(run_dir), _refinement(run_dir), _filters(run_dir), _safety(run_dir),
                     _matchups(run_dir), _exports(run_dir)]
    title = f"madr report: {run_dir.name} ({trained.config.system}, {trained.config.method})"
    return ("<!doctype html>\n<html lang=en><head><meta charset=utf-8>"
            f"<title>{_e(title)}</title><style>{STYLE}</style></head><body>\n"
            f"<h1>{_e(title)}</h1>\n" + "\n".join(s for s in sections if s)
            + f"\n<p class=muted>Written by madr {__version__} on {time.strftime('%Y-%m-%d %H:%M')} from "
              f"{_e(run_dir)}.</p>\n</body></html>\n")


def write_report(run_dir, out, trained, grid=None, warn=lambda m: None) -> Path:
    """Write ``build_report``'s page to ``out`` (replacing it) and return its path; ``grid`` must be of the
    run's game and objective (checked before anything is drawn)."""
    from madr.evaluate.brt import check_grid_matches
    from madr.files import atomic_write_text

    if grid is not None:
        try:
            check_grid_matches(trained.system, grid, trained.config.objective)
        except ValueError as exc:
            raise ValueError(f"grid: {exc}") from None
    atomic_write_text(Path(out), build_report(run_dir, trained, grid, warn=warn))
    return Path(out)
