# One image for the API, the workers and the one-shot migration (see docker-compose.yml).
# Debian 12 (bookworm) on purpose: its Blender 3.4.1 is the one diffopt_core/io/blender_import.py is tested with.
FROM python:3.11-slim-bookworm

# Blender (and the system numpy its glTF importer needs) for the fbx export: 168 packages, 672 MB. Build with
# --build-arg WITH_BLENDER=0 for an image without it: the API then answers 422 to fbx (it looks for `blender`).
ARG WITH_BLENDER=1
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 \
    OMP_NUM_THREADS=2 DIFFOPT_DATA_DIR=/data
RUN apt-get update && apt-get install -y --no-install-recommends libglib2.0-0 libgl1 \
    && if [ "$WITH_BLENDER" = 1 ]; then apt-get install -y --no-install-recommends blender python3-numpy; fi \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --create-home --uid 10001 diffopt && mkdir -p /data && chown diffopt /data
WORKDIR /srv/diffopt
COPY pyproject.toml README.md ./
COPY diffopt_core ./diffopt_core
COPY service ./service
COPY app ./app
COPY worker ./worker
COPY migrations ./migrations
COPY alembic.ini ./
# Editable, so alembic.ini and migrations/ (not part of the wheel) stay beside the code that finds them. The
# `video` extra (MediaPipe, whose opencv-contrib wheel needs libgl1) is what lets a worker take a video upload.
RUN pip install -e '.[video]'
USER diffopt
EXPOSE 8000
CMD ["uvicorn", "app.main:create_app", "--factory", "--host", "0.0.0.0", "--port", "8000", "--no-access-log"]
