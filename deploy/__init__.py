"""The latticetwin command, the site launcher, pictures and the demo."""
