# Namespace, shared settings, data volume and the zenoh router of the asbuilt stack.
apiVersion: v1
kind: Namespace
metadata:
  name: asbuilt
---
apiVersion: v1
kind: ConfigMap
metadata:
  name: asbuilt-env
  namespace: asbuilt
data:
  ASBUILT_ZENOH_CONNECT: tcp/zenoh.asbuilt.svc.cluster.local:7447
  ASBUILT_DATA_DIR: /data
  ASBUILT_LOG_LEVEL: INFO
---
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: asbuilt-data
  namespace: asbuilt
spec:
  accessModes: ["ReadWriteMany"]
  resources:
    requests:
      storage: 200Gi
---
apiVersion: v1
kind: ConfigMap
metadata:
  name: zenoh-router
  namespace: asbuilt
data:
  router.json5: |
    { mode: "router", listen: { endpoints: ["tcp/0.0.0.0:7447"] }, scouting: { multicast: { enabled: false } } }
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: zenoh
  namespace: asbuilt
spec:
  replicas: 1
  selector: { matchLabels: { app: zenoh } }
  template:
    metadata: { labels: { app: zenoh } }
    spec:
      containers:
        - name: zenoh
          image: eclipse/zenoh:1.10.2
          args: ["-c", "/etc/zenoh/router.json5"]
          ports: [{ containerPort: 7447 }]
          volumeMounts: [{ name: config, mountPath: /etc/zenoh }]
      volumes:
        - name: config
          configMap: { name: zenoh-router }
---
apiVersion: v1
kind: Service
metadata:
  name: zenoh
  namespace: asbuilt
spec:
  selector: { app: zenoh }
  ports: [{ port: 7447, targetPort: 7447 }]
