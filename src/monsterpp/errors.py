"""Exception types raised by monsterpp for problems a user can fix."""


class MonsterError(Exception):
    """Base class of all errors that monsterpp raises on purpose."""


class CheckpointError(MonsterError, ValueError):
    """A checkpoint file that cannot be read or does not fit a known model layout."""


class InputError(MonsterError, ValueError):
    """Images, tensors or options that the models cannot take as given."""
