"""Applications on top of every layer: the command line, the live Meshcat session, the
3-D replay and the diagram inspection."""
