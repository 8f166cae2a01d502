"""What every node of the graph shares: one main() and parameters declared from settings."""
