"""`python -m study.cli`: the `bitelab` command."""

from study.cli import app

app()
