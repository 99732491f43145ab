"""The `.hier` language: parse, type, check and format task hierarchies."""

from automa_dsl.checker import HierarchyGraph, analyse, check
from automa_dsl.diagnostics import Diagnostic, HierError, Span
from automa_dsl.loader import UnreadableSource, analyse_path, analyse_text, load
from automa_dsl.model import Hierarchy, Input, Module

__all__ = [
    "Diagnostic",
    "HierError",
    "Hierarchy",
    "HierarchyGraph",
    "Input",
    "Module",
    "Span",
    "UnreadableSource",
    "analyse",
    "analyse_path",
    "analyse_text",
    "check",
    "load",
]
