"""Sub-commands of ``automa``.

Every module here defines ``register(subparsers)``, which adds its parser and sets
``handler`` to a function ``(args) -> int``. Import heavy libraries (torch, robosuite)
inside the handler, so that ``automa check`` starts fast.
"""
