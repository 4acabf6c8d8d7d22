"""A module that fails while it is imported (tests/test_plugin_controller.py)."""

raise RuntimeError("this module cannot be imported")
