"""Exception types raised by monsterpp for problems a user can fix."""


class MonsterError(Exception):
    """Base class of all errors that monsterpp raises on purpose."""


class UnknownNameError(MonsterError, ValueError):
    """A name that no registry knows (a model, recipe, dataset, method, ...); the message lists the known ones."""


class CheckpointError(MonsterError, ValueError):
    """A checkpoint file that cannot be read or does not fit a known model layout."""


class InputError(MonsterError, ValueError):
    """Images, tensors or options that the models cannot take as given."""


class WeightsError(MonsterError):
    """Weights asked for by name that cannot be had: unknown name, offline and not cached, download failed."""


class WeightsNotFoundError(WeightsError, FileNotFoundError):
    """A checkpoint path that does not exist (and is not a registered name either)."""


class WeightsIntegrityError(WeightsError):
    """A weights file whose size or sha256 is not the recorded one (a corrupted or partial download)."""
