# One image for every asbuilt service; the service is chosen by the container command.
FROM python:3.11-slim-bookworm

RUN apt-get update \
    && apt-get install -y --no-install-recommends libusb-1.0-0 libgl1 libgomp1 \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /app
COPY requirements.lock ./
RUN pip install --no-cache-dir -r requirements.lock

COPY shared ./shared
COPY services ./services
RUN pip install --no-cache-dir --no-deps ./shared ./services/*

ENV ASBUILT_DATA_DIR=/data \
    ASBUILT_ZENOH_CONNECT=tcp/zenoh:7447 \
    PYTHONUNBUFFERED=1
VOLUME ["/data"]
CMD ["python", "-m", "asbuilt.gateway"]
