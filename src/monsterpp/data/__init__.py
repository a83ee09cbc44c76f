"""Data: file formats (``monsterpp.io.formats``); datasets and augmentation live in sibling modules."""
