"""The ground floor: errors, types, the registry type, precisions, devices, the model config, the ranks.

Imports: nothing of the package.

* :mod:`~monsterpp.core.errors`: the exceptions the package raises on purpose;
* :mod:`~monsterpp.core.types`: type aliases;
* :mod:`~monsterpp.core.registry`: :class:`~monsterpp.core.registry.Registry`, every named collection's type;
* :mod:`~monsterpp.core.precision`: precisions, autocast, the slow-precision warning;
* :mod:`~monsterpp.core.device`: :func:`~monsterpp.core.device.resolve_device`, in one process or on one rank;
* :mod:`~monsterpp.core.config`: :class:`~monsterpp.core.config.MonsterConfig`, the architecture of every model
  (below the weights catalogue, which records each file's config, and the models, which build from it);
* :mod:`~monsterpp.core.distributed`: the ``torchrun`` environment and the coordination of its ranks.
"""
