"""HTTP routes: jobs, artifacts, health and metrics."""
