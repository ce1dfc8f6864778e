"""An example third-party aiml plugin package."""
