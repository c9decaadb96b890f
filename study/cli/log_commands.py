"""`bitelab inspect`, `bitelab replay` and `bitelab export`: look at a trial file in rerun,
re-simulate it, run a counterfactual with another controller, or copy a study's trial out as one
self-contained file. Registered on the main typer app by study.cli.

Imports of the heavy modules (rerun, the simulator) happen inside the commands, so that
`bitelab --help` stays fast.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from study.cli.common import check_new_output_file, console, fail


def _trial_or_fail(trial: Path):
    """The trial file's TrialInfo, or exit 2 naming what is wrong with it (before anything is created)."""
    from study.log.reader import LogFileError, read_trial_info

    try:
        return read_trial_info(trial)
    except LogFileError as e:
        fail(str(e))


def register(app: typer.Typer) -> None:
    """Add the `inspect`, `replay` and `export` commands to `app`."""

    @app.command("export")
    def export_command(
        trial: Path = typer.Argument(..., help="A trial's MCAP file, e.g. one of a study's trials/ files."),
        out: Path = typer.Option(..., "--out", help="The self-contained copy to write (.mcap); must not exist yet."),
    ) -> None:
        """Copy a trial out of its study as one file that carries its scene and face texture inside."""
        from study.log.reader import LogFileError, read_assets
        from study.log.writer import export_trial

        try:
            read_assets(_trial_or_fail(trial))  # a missing or changed asset, too, before anything is created
        except LogFileError as e:
            fail(str(e))
        out = check_new_output_file(out, "--out", suffix=".mcap")
        try:
            export_trial(trial, out)
        except LogFileError as e:
            fail(str(e))
        console.print(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB), self-contained", markup=False, highlight=False)

    @app.command("inspect")
    def inspect_command(
        trial: Path = typer.Argument(..., help="A trial's MCAP file (from `bitelab trial`, `demo` or a study)."),
        save: Optional[Path] = typer.Option(None, "--save", help="Write a rerun recording (.rrd) here instead of "
                                                                  "opening the viewer; must not exist yet."),
    ) -> None:
        """Show a trial in rerun (scene, force and thresholds, phase, gains, cameras, events), or --save an .rrd."""
        from study.log.reader import LogFileError
        from study.tools.inspect_rerun import inspect_trial

        _trial_or_fail(trial)
        if save is not None:
            save = check_new_output_file(save, "--save", suffix=".rrd", kind="rerun's recording format")
        try:
            result = inspect_trial(trial, save)
        except LogFileError as e:
            fail(str(e))
        except RuntimeError as e:  # no viewer to spawn
            fail(f"cannot open the rerun viewer ({str(e).splitlines()[0]}); write the recording with "
                  f"--save OUT.rrd and open it where a viewer runs")
        if save is not None:
            console.print(f"wrote {save} ({save.stat().st_size / 1e6:.1f} MB) in {result.seconds:.2f} s; "
                          f"open it with `rerun {save}`", markup=False, highlight=False)
        else:
            console.print(f"sent {trial} to the rerun viewer in {result.seconds:.2f} s", markup=False, highlight=False)

    @app.command("replay")
    def replay_command(
        trial: Path = typer.Argument(..., help="A trial's MCAP file to re-simulate from its own records."),
        method: Optional[str] = typer.Option(None, "--method", help="Counterfactual: run this method (a key of "
                                             "data/methods.toml) with the recorded person, food and seeds."),
        out: Optional[Path] = typer.Option(None, "--out", help="Write the new trial here (must not exist yet); "
                                           "without it the replay goes to a temporary file."),
    ) -> None:
        """Re-simulate a trial from its file: identical, or where it first diverges (exit 1); --method: a counterfactual."""
        from bitelab_data import DataFileError
        from study.log.reader import LogFileError
        from study.tools.replay import replay

        info = _trial_or_fail(trial)
        methods = None
        if method is not None:
            from controller.config import load_methods

            try:
                methods = load_methods()
            except DataFileError as e:
                fail(str(e))
            if method not in methods:
                fail(f"--method {method!r} is not known; allowed: {', '.join(sorted(methods))}")
        if out is not None:
            out = check_new_output_file(out, "--out")
        try:
            report = replay(trial, method=method, out=out, methods=methods)
        except LogFileError as e:
            fail(str(e))
        except (RuntimeError, DataFileError) as e:
            fail(f"{trial}: cannot be re-simulated: {e}")
        console.print(report.summary(), markup=False, highlight=False)
        console.print(f"({report.seconds:.1f} s; recorded with bitelab {info.trial.get('software_version', '?')})",
                      markup=False, highlight=False)
        if not report.counterfactual and not report.identical:
            raise typer.Exit(code=1)
