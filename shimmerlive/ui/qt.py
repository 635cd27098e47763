"""The one module that imports PyQt6: everything in :mod:`shimmerlive.ui` takes Qt from here."""

from __future__ import annotations

from PyQt6 import QtCore, QtGui, QtWidgets
from PyQt6.QtCore import Qt

Signal = QtCore.pyqtSignal
Slot = QtCore.pyqtSlot

__all__ = ["Qt", "QtCore", "QtGui", "QtWidgets", "Signal", "Slot"]
