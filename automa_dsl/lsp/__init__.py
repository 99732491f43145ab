"""The `.hier` language server: diagnostics, completion, hover, navigation, rename, formatting.

`automa_dsl.lsp.server` speaks LSP over stdio with pygls; the other modules are plain
functions over the text and the front end's syntax tree, and need no pygls.
"""
