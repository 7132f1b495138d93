"""enact services package."""
