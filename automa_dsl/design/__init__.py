"""`automa design`: LLM-authored hierarchies with a validate-and-repair loop."""
