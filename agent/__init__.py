"""enact agent package."""
