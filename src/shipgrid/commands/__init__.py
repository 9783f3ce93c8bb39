"""The command line's groups, each registering its own subcommands on ``shipgrid``'s parser.

A group holds its subcommands' options and what they do: :mod:`.run`, :mod:`.service`
(``serve``, ``plant``), :mod:`.scenario`, :mod:`.check` (``check``, ``envelope``),
:mod:`.studies` (``reproduce``, ``sweep``, ``analyze``, ``compare``), :mod:`.bench`; beside
them the options several share (:mod:`.options`) and the output folders (:mod:`.folders`).
:mod:`shipgrid.cli` assembles the parser, runs the command and maps its errors to exit codes.
"""
