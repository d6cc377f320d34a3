# GPU override: one model server per GPU (vLLM serving Qwen2.5-VL), VLM workers pointed at them,
# renderer on gsplat, segmenter on SAM. CPU-only workers keep scaling by replicas.
# docker compose -f docker-compose.yml -f deploy/compose.gpu.yml up -d
services:
  vllm-gpu0:
    image: vllm/vllm-openai:v0.11.0
    command: ["--model", "/models/Qwen2.5-VL-7B-Instruct", "--served-model-name", "qwen2.5-vl", "--max-model-len", "16384"]
    volumes:
      - ${ASBUILT_MODELS_DIR:-./models}:/models:ro
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              device_ids: ["0"]
              capabilities: [gpu]

  vllm-gpu1:
    image: vllm/vllm-openai:v0.11.0
    command: ["--model", "/models/Qwen2.5-VL-7B-Instruct", "--served-model-name", "qwen2.5-vl", "--max-model-len", "16384"]
    volumes:
      - ${ASBUILT_MODELS_DIR:-./models}:/models:ro
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              device_ids: ["1"]
              capabilities: [gpu]

  vlm_worker:
    environment:
      ASBUILT_ZENOH_CONNECT: tcp/zenoh:7447
      ASBUILT_DATA_DIR: /data
      ASBUILT_VLM_BACKEND: openai
      ASBUILT_VLM_OPENAI_BASE_URL: http://vllm-gpu0:8000/v1
      ASBUILT_VLM_OPENAI_MODEL: qwen2.5-vl
    deploy:
      replicas: 4

  vlm_worker_gpu1:
    image: asbuilt:0.1.0
    command: ["python", "-m", "asbuilt.vlm_worker"]
    depends_on: [zenoh, vllm-gpu1]
    environment:
      ASBUILT_ZENOH_CONNECT: tcp/zenoh:7447
      ASBUILT_DATA_DIR: /data
      ASBUILT_VLM_BACKEND: openai
      ASBUILT_VLM_OPENAI_BASE_URL: http://vllm-gpu1:8000/v1
      ASBUILT_VLM_OPENAI_MODEL: qwen2.5-vl
    volumes:
      - asbuilt-data:/data
    deploy:
      replicas: 4

  renderer:
    environment:
      ASBUILT_ZENOH_CONNECT: tcp/zenoh:7447
      ASBUILT_DATA_DIR: /data
      ASBUILT_RENDERER_BACKEND: gsplat
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu]

  segmenter:
    environment:
      ASBUILT_ZENOH_CONNECT: tcp/zenoh:7447
      ASBUILT_DATA_DIR: /data
      ASBUILT_SEGMENTER_BACKEND: sam
      ASBUILT_SEGMENTER_SAM_CHECKPOINT: /models/sam_vit_h_4b8939.pth
      ASBUILT_SEGMENTER_SAM_MODEL_TYPE: vit_h
    volumes:
      - asbuilt-data:/data
      - ${ASBUILT_MODELS_DIR:-./models}:/models:ro
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu]
