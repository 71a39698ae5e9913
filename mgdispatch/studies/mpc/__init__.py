"""mpc: see docs/architecture.md."""
