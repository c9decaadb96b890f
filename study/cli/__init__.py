"""`bitelab`: run feeding trials and studies in simulation, and look at what they recorded."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.table import Table

from bitelab_data import DataFileError
from study.cli.common import (METHODS_OPTION_HELP, check_choice, check_new_output_file, check_output_folder, console, fail,
                              fail_machine, load_methods_checked)
from study.cli.log_commands import register as register_log_commands
from study.cli.study_commands import study_app
from study.cli.tune_commands import register as register_tune_command

app = typer.Typer(add_completion=False, no_args_is_help=True, help=__doc__)
app.add_typer(study_app, name="study")
register_log_commands(app)
register_tune_command(app)


def print_timeline(result) -> None:
    table = Table(title=f"{result.spec.method} feeding {result.spec.food} (seed {result.spec.seed})", show_lines=False)
    table.add_column("t [s]", justify="right")
    table.add_column("event")
    table.add_column("detail")
    for e in result.events:
        if e.kind in ("gains",):
            continue
        table.add_row(f"{e.t_s:.3f}", e.kind, e.detail)
    console.print(table)
    o = result.outcome
    colour = "green" if o.outcome == "success" else "yellow"
    console.print(f"outcome: [bold {colour}]{o.outcome}[/]" + (f" ({o.cause})" if o.cause else "")
                  + f" after {result.duration_s:.2f} s of simulated time")


@app.command()
def trial(
    method: str = typer.Option("ours", help="Feeding method: a key of data/methods.toml (ours, less_reactive, more_reactive, fixed_pose, human_oracle) or of a --methods file."),
    food: str = typer.Option("strawberry", help="Food: a key of data/foods.toml (broccoli, blueberry, cherry_tomato, strawberry, carrot, pineapple, tofu, cheesecake)."),
    seed: int = typer.Option(0, help="Seed of the trial's random draws (person, sensor noise, food placement)."),
    out: Path = typer.Option(Path("runs/trial.mcap"), help="MCAP file to write; must not exist yet."),
    methods_files: Optional[list[Path]] = typer.Option(None, "--methods", help=METHODS_OPTION_HELP),
) -> None:
    """Run one simulated bite transfer, print its timeline and write it to an MCAP file."""
    from sim.food import load_foods
    from study.trial.runner import TrialSpec, run_trial

    methods = load_methods_checked(methods_files)
    try:
        foods = load_foods()
    except DataFileError as e:
        fail(str(e))
    if seed < 0:
        fail(f"--seed {seed} is not allowed; seeds are integers >= 0")
    check_choice(method, sorted(methods), "--method")
    check_choice(food, sorted(foods), "--food")
    out = check_new_output_file(out)
    try:
        result = run_trial(TrialSpec(method, food, seed), out, methods=methods, foods=foods)
    except OSError as e:
        fail_machine(f"writing {str(out)!r} failed: {e.strerror or e}; nothing was written")
    print_timeline(result)
    console.print(f"wrote {out}")


@app.command()
def demo(out: Path = typer.Option(Path("runs/demo"), help="Folder for the demo's recordings.")) -> None:
    """The main job on built-in defaults: one trial per method (strawberry, seed 0)."""
    from controller.config import load_methods
    from study.trial.runner import TrialSpec, run_trial

    out.mkdir(parents=True, exist_ok=True)
    summary = Table(title="bitelab demo: one strawberry per method")
    for col in ("method", "outcome", "cause", "bite at [s]", "file"):
        summary.add_column(col)
    for name in load_methods():
        path = out / f"{name}_strawberry_seed0.mcap"
        if path.exists():
            console.print(f"{path} exists, kept as it is")
            continue
        result = run_trial(TrialSpec(name, "strawberry", 0), path)
        bite = next((f"{e.t_s:.2f}" for e in result.events if e.kind == "bite_detected"), "-")
        summary.add_row(name, result.outcome.outcome, result.outcome.cause, bite, str(path))
    console.print(summary)


@app.command()
def analyze(
    target: str = typer.Argument(..., help="A study folder to analyse, or 'wrist' for the wrist-joint IK study."),
    out: Path = typer.Option(..., help="Folder for the report, tables and figures."),
    poses: int = typer.Option(10_000, help="wrist: number of sampled feeding tool poses (1..100000)."),
    seed: int = typer.Option(0, help="wrist: seed of the pose sampler (>= 0)."),
    verify: bool = typer.Option(False, "--verify", help="Check every byte of every log file (CRCs of all chunks, attachments and sections) before reading; damaged files are named and left out."),
) -> None:
    """Regenerate the paper's results from a study's logs, or run the wrist study (`analyze wrist`)."""
    if target == "wrist":
        from analysis.wrist_study import run_wrist_study

        if not 1 <= poses <= 100_000:
            fail(f"--poses {poses} is not allowed; use 1..100000")
        if seed < 0:
            fail(f"--seed {seed} is not allowed; seeds are integers >= 0")
        result = run_wrist_study(check_output_folder(out), n_poses=poses, seed=seed)
        console.print(result.summary.to_string(index=False))
        console.print(f"wrist study: {poses} poses; report {result.paths['report_md']}")
        return
    from analysis.report import write_report

    study_dir = Path(target)
    if not study_dir.is_dir():
        fail(f"study folder {target!r} does not exist; give a folder written by `bitelab study run`, or 'wrist'")
    if not any(study_dir.glob("*/session.mcap")):
        fail(f"{target!r} is not a study folder: it holds no participant session (P01/session.mcap, ...); "
              "give a folder written by `bitelab study run`, or 'wrist'")
    _check_paper_methods(study_dir)
    report = write_report(study_dir, check_output_folder(out), verify=verify)
    for name, why in report.logs.skipped:
        console.print(f"[yellow]warning:[/] left out {name}: {why}")
    console.print(f"read {len(report.logs.read)} files in {report.seconds:.1f} s; report: {report.path}")


def _check_paper_methods(study_dir: Path) -> None:
    """The report is the paper's: its tables and statistics are for the paper's five methods."""
    from analysis.tables import METHODS
    from bitelab_data import load_toml
    from study.session.runner import STUDY_FILE

    try:
        methods = load_toml(study_dir / STUDY_FILE).get("study", {}).get("methods", [])
    except DataFileError:
        return  # no or a damaged study.toml: the report reads the sessions and names what it cannot use
    other = sorted(set(methods) - set(METHODS))
    if other:
        fail(f"{str(study_dir)!r} compares methods {other} beside the paper's; the report's tables and statistics are "
             f"for the paper's methods ({', '.join(METHODS)}) only. Run such a study with those, or compare a tuned "
             f"method with benchmarks/tuning_value.py")


def main() -> None:  # pragma: no cover
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
