"""Package data: the shipped headless scenarios and their scripts."""
