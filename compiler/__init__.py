"""Lowering of checked hierarchies into plans, and the generic model that runs them."""
