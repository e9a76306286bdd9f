"""Application workflows: input files -> domain stages -> output files.

One module per end-to-end run (:mod:`.mono`, :mod:`.stereo`, :mod:`.rig`, :mod:`.chessboard`,
:mod:`.check`); each returns a frozen record of what it did (:class:`~.mono.MonoRun`, ...).
They are the only code that expands folders into image files (:mod:`.files`) and writes
output files; the commands in :mod:`runecal.commands` parse arguments, call one of them and
print its record. Modules are imported on use (``runecal.workflows.mono``), so that importing
the package costs nothing.
"""
