# visplan service: the REST API with its planning worker processes.
#   docker build -t visplan .
#   docker run -p 8000:8000 -v visplan-data:/data visplan
# Configuration through VISPLAN_* environment variables (see README.md), e.g.
#   -e VISPLAN_WORKERS=4 -e VISPLAN_API_KEYS=key1,key2 -e VISPLAN_DATABASE_URL=postgresql://...
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    VISPLAN_DATA_DIR=/data \
    VISPLAN_PORT=8000

WORKDIR /app
COPY pyproject.toml README.md ./
COPY planner ./planner
COPY robot_adapter ./robot_adapter
COPY service ./service
RUN pip install ".[step,postgres]" \
    && useradd --system --uid 10001 --user-group --home-dir /data --no-create-home visplan \
    && mkdir -p /data && chown visplan:visplan /data

USER visplan
VOLUME ["/data"]
EXPOSE 8000

HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:%s/healthz' % os.environ.get('VISPLAN_PORT', '8000'), timeout=4)"]

ENTRYPOINT ["visplan", "serve", "--host", "0.0.0.0"]
