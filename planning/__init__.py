"""shelfpick.planning."""
