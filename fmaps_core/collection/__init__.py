"""Maps within a collection of shapes and their consistency (§8.2)."""
