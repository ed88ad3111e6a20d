"""Reports drawn from recorded sessions: figures and documents for the clinic (matplotlib)."""
