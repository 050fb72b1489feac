# NeedleGuide services image: one image, one service per container (the command picks which).
FROM python:3.11-slim
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 NUMBA_CACHE_DIR=/tmp/numba-cache
WORKDIR /opt/needleguide
COPY pyproject.toml README.md ./
COPY app ./app
COPY robots ./robots
RUN pip install --no-cache-dir -e . \
    && useradd --system --uid 10001 needleguide \
    && python -m app.precompile
USER needleguide
ENTRYPOINT ["needleguide"]
CMD ["--help"]
