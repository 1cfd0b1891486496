"""Plugins used only by the tests (loaded through DSBENCH_PLUGINS=plugins.faulty)."""
