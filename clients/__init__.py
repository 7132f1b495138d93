"""enact clients package."""
