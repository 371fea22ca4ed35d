"""`python -m contact_planner.cli <command>`: the `contact-planner` command."""

import sys

from contact_planner.cli.commands import main

sys.exit(main())
