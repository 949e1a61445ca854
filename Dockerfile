# The agrifleet mission service: REST + WebSocket API, dashboard, MAVLink links.
# Build: docker build -t agrifleet-gcs .      (docker-compose.yml builds it for you)

# The dashboard's libraries come from npm (web/package.json), as on a developer machine.
FROM node:20-slim AS web
WORKDIR /src/web
COPY web/ ./
RUN if [ -f package-lock.json ]; then npm ci --omit=dev; elif [ -f package.json ]; then npm install --omit=dev; fi

FROM python:3.11-slim
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 MAVLINK20=1
WORKDIR /app
COPY pyproject.toml README.md ./
COPY gcs/ gcs/
RUN pip install --no-cache-dir '.[postgres]'
# the planner's numba code compiled at build time into a cache the service reads
ENV NUMBA_CACHE_DIR=/app/numba-cache
RUN python -m gcs.planning.planner
COPY --from=web /src/web/ web/
COPY examples/ examples/
# The service listens on 8000 (HTTP) and on 14540-14544/udp for the autopilots' offboard links.
EXPOSE 8000 14540-14544/udp
RUN useradd --create-home gcs && mkdir -p /data && chown gcs /data && chown -R gcs /app/numba-cache
USER gcs
ENV GCS_HOST=0.0.0.0 GCS_PORT=8000 GCS_DATA_DIR=/data
HEALTHCHECK --interval=10s --timeout=3s CMD python -c "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/health')"
CMD ["gcs", "serve"]
