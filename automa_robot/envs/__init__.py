"""robosuite environments for the automa tasks; importing registers them with robosuite."""
