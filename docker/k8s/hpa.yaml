# Scales on CPU (a busy replica's workers are CPU-bound); the queue depth from /metrics is the better
# signal once a Prometheus adapter exposes it (docs/deploy.md, "Running at scale").
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: clshade-server
  labels:
    app.kubernetes.io/name: clshade
    app.kubernetes.io/component: server
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: clshade-server
  minReplicas: 3
  maxReplicas: 20
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 70
  behavior:
    scaleUp:
      stabilizationWindowSeconds: 30
      policies:
        - type: Pods
          value: 4
          periodSeconds: 60
    scaleDown:
      # Slow: a replica that goes away drains its in-flight renders first.
      stabilizationWindowSeconds: 300
      policies:
        - type: Pods
          value: 1
          periodSeconds: 60
