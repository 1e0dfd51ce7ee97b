"""The domains modeground ships; each folder implements :class:`modeground.domain.Domain`."""
