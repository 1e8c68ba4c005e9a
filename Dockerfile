# visplan service: the REST API with its planning worker processes (the embedded default),
# or, scaled out, the API alone (`serve --executor celery`) and `worker` containers on one
# PostgreSQL store and one broker: compose.yaml, docs/service.md "Scaling out".
#   docker build -t visplan .
#   docker run -p 8000:8000 -v visplan-data:/data visplan
# Configuration through VISPLAN_* environment variables (see README.md), e.g.
#   -e VISPLAN_WORKERS=4 -e VISPLAN_API_KEYS=key1,key2 -e VISPLAN_DATABASE_URL=postgresql://...
# Every Python package is pinned by constraints.txt (the versions the tests ran with);
# tests/test_deployment.py checks this file, no Docker engine ran it where it was written.
FROM python:3.11.7-slim-bookworm

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    VISPLAN_DATA_DIR=/data \
    VISPLAN_PORT=8000

WORKDIR /app
COPY pyproject.toml README.md constraints.txt ./
COPY planner ./planner
COPY robot_adapter ./robot_adapter
COPY service ./service
RUN pip install -c constraints.txt ".[step,postgres,celery]" \
    && groupadd --system --gid 10001 visplan \
    && useradd --system --uid 10001 --gid 10001 --home-dir /data --no-create-home visplan \
    && mkdir -p /data && chown 10001:10001 /data

# numeric, so that Kubernetes' runAsNonRoot can check it without reading /etc/passwd
USER 10001:10001
VOLUME ["/data"]
EXPOSE 8000

HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:%s/healthz' % os.environ.get('VISPLAN_PORT', '8000'), timeout=4)"]

ENTRYPOINT ["visplan"]
CMD ["serve", "--host", "0.0.0.0"]
