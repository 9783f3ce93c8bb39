"""The command line's groups, each registering its own subcommands on ``shipgrid``'s parser.

:mod:`shipgrid.cli` builds the parser, maps errors to exit codes and runs the command; a group
here holds its subcommand's options and what it does.
"""
