"""`bitelab tune`: tune one virtual participant's force gains (study/tuning.py). Registered on the
main typer app by study.cli; optuna and the simulator are imported when the command runs."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Optional

import typer

from study.cli_common import check_choice, check_output_folder, console, fail, fail_machine


def register(app: typer.Typer) -> None:
    """Add the `tune` command to `app`."""

    @app.command()
    def tune(
        participant_seed: int = typer.Option(..., "--participant-seed", help="The participant: P01 of `bitelab study "
                                             "run --seed S` (its person, foods and questionnaire model); >= 0."),
        food: Optional[list[str]] = typer.Option(None, "--food", help="A food to tune on (repeat for more); default: "
                                                 "the participant's foods in data/study.toml's plan."),
        budget: Optional[int] = typer.Option(None, help="Evaluations in all, the baseline (Ours) included; 1..1000; "
                                             "default data/tuning.toml's (40). A larger one continues a run."),
        seed: int = typer.Option(0, help="Seed of the TPE sampler (>= 0): the same seed gives the same history."),
        out: Path = typer.Option(..., "--out", help="Folder for the history, the trial files and the tuned method: "
                                 "new or empty, or an earlier `bitelab tune --out` of the same settings to continue."),
    ) -> None:
        """Tune entry and exit kP / kI for one virtual participant (optuna TPE); writes OUT/methods.toml."""
        from bitelab_data import DataFileError
        from controller.config import load_methods
        from sim.food import load_foods
        from study.tuning import MAX_BUDGET, TuningError, TuningParticipant, gains_of, is_tuning_folder, \
            load_tuning_config, tune as run_tuning

        for name, value in (("--participant-seed", participant_seed), ("--seed", seed)):
            if value < 0:
                fail(f"{name} {value} is not allowed; seeds are integers >= 0")
        if budget is not None and not 1 <= budget <= MAX_BUDGET:
            fail(f"--budget {budget} is not allowed; use 1..{MAX_BUDGET} evaluations")
        try:
            config, foods, methods = load_tuning_config(), load_foods(), load_methods()
        except DataFileError as e:
            fail(str(e))
        for f in food or ():
            check_choice(f, sorted(foods), "--food")
        if food and len(set(food)) != len(food):
            fail(f"--food {' '.join(food)}: each food once (repeated: "
                 f"{', '.join(sorted({f for f in food if food.count(f) > 1}))}); trials per food are data/tuning.toml's")
        out = Path(out)
        if out.is_dir() and any(p.name != ".tune.lock" for p in out.iterdir()) and not is_tuning_folder(out):
            fail(f"--out {str(out)!r} is not empty and holds no tuning run; give a new or empty folder")
        check_output_folder(out)
        participant = TuningParticipant.from_seed(participant_seed, food or None)
        total = budget if budget is not None else config.budget
        per = len(participant.foods) * config.trials_per_food
        console.print(f"tuning participant seed {participant_seed} (person seed {participant.person_seed}) on "
                      f"{', '.join(participant.foods)}: {total} evaluations of {per} trial{'s' * (per != 1)}, "
                      f"sampler seed {seed}, into {out}", highlight=False)

        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, \
            TimeRemainingColumn

        t0 = time.perf_counter()
        progress = Progress(TextColumn("evaluations"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                            TextColumn("left"), TimeRemainingColumn(), TextColumn("{task.description}"), console=console)
        task = progress.add_task("", total=total)

        def on_progress(done, last, top) -> None:
            progress.update(task, completed=min(done, total), description=f"best: {top.describe()}" if top else "")

        try:
            with progress:
                result = run_tuning(participant, out, budget=budget, seed=seed, config=config, methods=methods,
                                    on_progress=on_progress)
        except KeyboardInterrupt:
            console.print(f"\ninterrupted: every finished evaluation is saved in {out}; continue with the same "
                          f"command", highlight=False)
            raise typer.Exit(code=130)
        except (TuningError, DataFileError) as e:
            fail(str(e))
        except OSError as e:
            fail_machine(f"tuning into {str(out)!r} failed: {e.strerror or e}; what finished is saved there")
        _print_result(result, gains_of(methods[config.base_method]), config.base_method, gains_of(result.method))
        n = result.trials_run
        console.print(f"{result.evaluations} evaluations ({n} trial{'s' * (n != 1)} run now) in "
                      f"{time.perf_counter() - t0:.1f} s; wrote {result.methods_file}", highlight=False)


def _print_result(result, base_gains: dict, base_name: str, tuned_gains: dict) -> None:
    from rich.table import Table

    table = Table(title=f"{result.method.name}: evaluation {result.evaluation} of {result.evaluations}",
                  title_justify="left")
    for col in ("", base_name, result.method.name):
        table.add_column(col, justify="left" if not col else "right")
    for name, value in base_gains.items():
        table.add_row(name, f"{value:.3g}", f"{tuned_gains[name]:.3g}")
    table.add_row("tuning trials", result.baseline.describe(), result.score.describe())
    console.print(table)
