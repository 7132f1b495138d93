"""enact sim package."""
