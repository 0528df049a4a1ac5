# The ARTgrid image: the `artgrid` command as entry point (serve, bridge, sim-arm, ...), run as a non-root user.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

RUN groupadd --system artgrid && useradd --system --gid artgrid --home-dir /home/artgrid --create-home artgrid

WORKDIR /opt/artgrid
COPY pyproject.toml README.md ./
COPY schemas ./schemas
COPY service ./service
COPY client ./client
COPY robot_bridge ./robot_bridge
RUN pip install . && mkdir -p /data && chown artgrid:artgrid /data

USER artgrid
WORKDIR /home/artgrid
VOLUME ["/data"]
EXPOSE 8000 7447

ENTRYPOINT ["artgrid"]
CMD ["serve", "--host", "0.0.0.0", "--port", "8000", "--data-dir", "/data"]
