"""``python -m estimation`` is the ``calgraph`` command."""

from calgraph.estimation.cli import run_cli

if __name__ == "__main__":
    run_cli()
