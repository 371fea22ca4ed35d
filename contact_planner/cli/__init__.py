"""The `contact-planner` command line: the parser (`args`), the commands (`commands`), the default run
(`demo`) and servo calibration (`calibrate`). `main(argv)` runs one command in-process."""

from contact_planner.cli.commands import main

__all__ = ["main"]
