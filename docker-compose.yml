# The asbuilt stack on one site server: a zenoh router and one container per service.
# GPU model servers: add deploy/compose.gpu.yml (docker compose -f docker-compose.yml -f deploy/compose.gpu.yml up).
name: asbuilt

x-service: &service
  image: asbuilt:0.1.0
  build:
    context: .
    dockerfile: Dockerfile
  restart: unless-stopped
  depends_on:
    - zenoh
  environment:
    ASBUILT_ZENOH_CONNECT: tcp/zenoh:7447
    ASBUILT_DATA_DIR: /data
    ASBUILT_LOG_LEVEL: INFO
  volumes:
    - asbuilt-data:/data

services:
  zenoh:
    image: eclipse/zenoh:1.10.2
    restart: unless-stopped
    command: ["-c", "/etc/zenoh/router.json5"]
    volumes:
      - ./deploy/zenoh/router.json5:/etc/zenoh/router.json5:ro
    ports:
      - "7447:7447"

  gateway:
    <<: *service
    command: ["python", "-m", "asbuilt.gateway"]
    environment:
      ASBUILT_ZENOH_CONNECT: tcp/zenoh:7447
      ASBUILT_DATA_DIR: /data
      ASBUILT_GATEWAY_HOST: 0.0.0.0
      ASBUILT_GATEWAY_PORT: "8080"
      ASBUILT_TOKENS: ${ASBUILT_TOKENS:?set ASBUILT_TOKENS (token=project,...) before exposing the gateway}
    ports:
      - "8080:8080"

  orchestrator:
    <<: *service
    command: ["python", "-m", "asbuilt.orchestrator"]

  renderer:
    <<: *service
    command: ["python", "-m", "asbuilt.renderer"]

  segmenter:
    <<: *service
    command: ["python", "-m", "asbuilt.segmenter"]

  vlm_broker:
    <<: *service
    command: ["python", "-m", "asbuilt.vlm_broker"]

  vlm_worker:
    <<: *service
    command: ["python", "-m", "asbuilt.vlm_worker"]
    deploy:
      replicas: 2

  reasoner:
    <<: *service
    command: ["python", "-m", "asbuilt.reasoner"]

  localiser:
    <<: *service
    command: ["python", "-m", "asbuilt.localiser"]

  fusion:
    <<: *service
    command: ["python", "-m", "asbuilt.fusion"]

volumes:
  asbuilt-data:
