# One Deployment per asbuilt service; VLM workers scale by replicas (or the HorizontalPodAutoscaler).
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: gateway
  namespace: asbuilt
spec:
  replicas: 1
  selector: { matchLabels: { app: gateway } }
  template:
    metadata: { labels: { app: gateway } }
    spec:
      containers:
        - name: gateway
          image: asbuilt:0.1.0
          command: ["python", "-m", "asbuilt.gateway"]
          envFrom: [{ configMapRef: { name: asbuilt-env } }]
          env:
            - { name: ASBUILT_GATEWAY_HOST, value: "0.0.0.0" }
            - { name: ASBUILT_GATEWAY_PORT, value: "8080" }
            - name: ASBUILT_TOKENS
              valueFrom: { secretKeyRef: { name: asbuilt-tokens, key: tokens } }
          ports: [{ containerPort: 8080 }]
          readinessProbe: { httpGet: { path: /readyz, port: 8080 }, periodSeconds: 5 }
          livenessProbe: { httpGet: { path: /livez, port: 8080 }, periodSeconds: 10 }
          volumeMounts: [{ name: data, mountPath: /data }]
      volumes:
        - name: data
          persistentVolumeClaim: { claimName: asbuilt-data }
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: orchestrator
  namespace: asbuilt
spec:
  replicas: 1
  selector: { matchLabels: { app: orchestrator } }
  template:
    metadata: { labels: { app: orchestrator } }
    spec:
      containers:
        - name: orchestrator
          image: asbuilt:0.1.0
          command: ["python", "-m", "asbuilt.orchestrator"]
          envFrom: [{ configMapRef: { name: asbuilt-env } }]
          volumeMounts: [{ name: data, mountPath: /data }]
      volumes:
        - name: data
          persistentVolumeClaim: { claimName: asbuilt-data }
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: renderer
  namespace: asbuilt
spec:
  replicas: 1
  selector: { matchLabels: { app: renderer } }
  template:
    metadata: { labels: { app: renderer } }
    spec:
      containers:
        - name: renderer
          image: asbuilt:0.1.0
          command: ["python", "-m", "asbuilt.renderer"]
          envFrom: [{ configMapRef: { name: asbuilt-env } }]
          volumeMounts: [{ name: data, mountPath: /data }]
      volumes:
        - name: data
          persistentVolumeClaim: { claimName: asbuilt-data }
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: segmenter
  namespace: asbuilt
spec:
  replicas: 1
  selector: { matchLabels: { app: segmenter } }
  template:
    metadata: { labels: { app: segmenter } }
    spec:
      containers:
        - name: segmenter
          image: asbuilt:0.1.0
          command: ["python", "-m", "asbuilt.segmenter"]
          envFrom: [{ configMapRef: { name: asbuilt-env } }]
          volumeMounts: [{ name: data, mountPath: /data }]
      volumes:
        - name: data
          persistentVolumeClaim: { claimName: asbuilt-data }
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: vlm-broker
  namespace: asbuilt
spec:
  replicas: 1
  selector: { matchLabels: { app: vlm-broker } }
  template:
    metadata: { labels: { app: vlm-broker } }
    spec:
      containers:
        - name: vlm-broker
          image: asbuilt:0.1.0
          command: ["python", "-m", "asbuilt.vlm_broker"]
          envFrom: [{ configMapRef: { name: asbuilt-env } }]
          volumeMounts: [{ name: data, mountPath: /data }]
      volumes:
        - name: data
          persistentVolumeClaim: { claimName: asbuilt-data }
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: vlm-worker
  namespace: asbuilt
spec:
  replicas: 3
  selector: { matchLabels: { app: vlm-worker } }
  template:
    metadata: { labels: { app: vlm-worker } }
    spec:
      containers:
        - name: vlm-worker
          image: asbuilt:0.1.0
          command: ["python", "-m", "asbuilt.vlm_worker"]
          envFrom: [{ configMapRef: { name: asbuilt-env } }]
          volumeMounts: [{ name: data, mountPath: /data }]
      volumes:
        - name: data
          persistentVolumeClaim: { claimName: asbuilt-data }
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: reasoner
  namespace: asbuilt
spec:
  replicas: 1
  selector: { matchLabels: { app: reasoner } }
  template:
    metadata: { labels: { app: reasoner } }
    spec:
      containers:
        - name: reasoner
          image: asbuilt:0.1.0
          command: ["python", "-m", "asbuilt.reasoner"]
          envFrom: [{ configMapRef: { name: asbuilt-env } }]
          volumeMounts: [{ name: data, mountPath: /data }]
      volumes:
        - name: data
          persistentVolumeClaim: { claimName: asbuilt-data }
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: localiser
  namespace: asbuilt
spec:
  replicas: 1
  selector: { matchLabels: { app: localiser } }
  template:
    metadata: { labels: { app: localiser } }
    spec:
      containers:
        - name: localiser
          image: asbuilt:0.1.0
          command: ["python", "-m", "asbuilt.localiser"]
          envFrom: [{ configMapRef: { name: asbuilt-env } }]
          volumeMounts: [{ name: data, mountPath: /data }]
      volumes:
        - name: data
          persistentVolumeClaim: { claimName: asbuilt-data }
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: fusion
  namespace: asbuilt
spec:
  replicas: 1
  selector: { matchLabels: { app: fusion } }
  template:
    metadata: { labels: { app: fusion } }
    spec:
      containers:
        - name: fusion
          image: asbuilt:0.1.0
          command: ["python", "-m", "asbuilt.fusion"]
          envFrom: [{ configMapRef: { name: asbuilt-env } }]
          volumeMounts: [{ name: data, mountPath: /data }]
      volumes:
        - name: data
          persistentVolumeClaim: { claimName: asbuilt-data }
---
apiVersion: v1
kind: Service
metadata:
  name: gateway
  namespace: asbuilt
spec:
  selector: { app: gateway }
  ports: [{ port: 80, targetPort: 8080 }]
---
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: vlm-worker
  namespace: asbuilt
spec:
  scaleTargetRef: { apiVersion: apps/v1, kind: Deployment, name: vlm-worker }
  minReplicas: 1
  maxReplicas: 16
  metrics:
    - type: Resource
      resource: { name: cpu, target: { type: Utilization, averageUtilization: 70 } }
