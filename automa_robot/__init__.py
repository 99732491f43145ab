"""The robot side: robosuite tasks, scripted experts, datasets and labels."""
