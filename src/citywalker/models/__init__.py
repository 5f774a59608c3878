"""Image encoders, the CityWalker policy and checkpoint import."""
