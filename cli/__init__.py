"""The ``zenrl`` command line: its subcommands, their flags, and what each prints for the user."""
