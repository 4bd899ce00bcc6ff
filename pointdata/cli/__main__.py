"""``python -m pointdata.cli`` (and ``torchrun -m pointdata.cli``) runs the pointdata command."""

from . import main

main()
