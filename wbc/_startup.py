"""Imported first by ``wbc/__init__.py``: when this process is the ``wbc`` command, the stop
signals are handled from here on, before anything else of wbc, NumPy or Pinocchio loads (see
:mod:`wbc.util.signals`; keep the imports of both modules to the standard library's smallest)."""

from wbc.util.signals import install_for_cli

install_for_cli()
