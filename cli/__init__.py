"""camp-cli: the project's command line (thin click wrappers over library functions)."""
