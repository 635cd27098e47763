"""The one module that imports PyQt6: everything in :mod:`shimmerlive.ui` takes Qt from here."""

from __future__ import annotations

from typing import Any

from PyQt6 import QtCore, QtGui, QtWidgets
from PyQt6.QtCore import Qt

# typed loosely: the PyQt6 stubs make mypy demand keyword arguments a signal does not need
Signal: Any = QtCore.pyqtSignal
Slot: Any = QtCore.pyqtSlot

__all__ = ["Qt", "QtCore", "QtGui", "QtWidgets", "Signal", "Slot"]
