"""First-party aiml plugins, registered through the same entry points third parties use."""
