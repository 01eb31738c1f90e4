"""Private helpers: atomic durable writes, hashing, JSON, the executor."""
