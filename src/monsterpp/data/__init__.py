"""Data: file formats (``monsterpp.data.formats``); datasets and augmentation live in sibling modules."""
