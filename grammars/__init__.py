"""Grammar files of the automa languages, shipped as package data of ``automa_dsl``."""
