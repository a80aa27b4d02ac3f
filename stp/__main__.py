"""`python -m stp` runs the `stp` command."""

from stp.cli import main

main()
