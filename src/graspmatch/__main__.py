"""``python -m graspmatch``: the same as the ``graspmatch`` command."""

from graspmatch.cli import entry

entry()
