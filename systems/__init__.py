"""shelfpick.systems."""
