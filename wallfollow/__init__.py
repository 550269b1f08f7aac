"""wallfollow: the application layer (the command line). It may import every room; nothing imports it."""
