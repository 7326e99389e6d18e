"""The Celery worker: one task that runs a job's pipeline and records the outcome in the job row."""
