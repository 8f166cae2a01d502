"""How the osf-push graph starts and is exercised: push_demo, trials in the simulator."""
