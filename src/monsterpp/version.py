"""The package version (one place: the command line, the hub's user agent and ``monsterpp.__version__``)."""

__version__ = "0.1.0"
