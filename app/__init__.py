"""The DiffOpt job service: FastAPI over a Celery queue. Never imports torch; jobs are sent by task name."""
