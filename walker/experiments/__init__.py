"""One module per paper study."""
