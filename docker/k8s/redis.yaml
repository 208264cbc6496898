# The jobs' queue and state (docs/deploy.md, "Jobs over Redis"): one Redis 7 with AOF (fsync on
# every write) on its own ReadWriteOnce volume, so a restarted pod comes back with every job and
# every acknowledged frame. One replica: the replicas of clshade-server keep working through a
# restart (they back off and reconnect); for a Redis that survives node loss use Sentinel or a
# managed Redis and point CLSHADE_QUEUE at it.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: clshade-redis
  labels:
    app.kubernetes.io/name: clshade
    app.kubernetes.io/component: queue
spec:
  serviceName: clshade-redis
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: clshade
      app.kubernetes.io/component: queue
  template:
    metadata:
      labels:
        app.kubernetes.io/name: clshade
        app.kubernetes.io/component: queue
    spec:
      terminationGracePeriodSeconds: 30
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 999
        runAsGroup: 999
        fsGroup: 999
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: redis
          image: docker.io/library/redis:7.0
          imagePullPolicy: IfNotPresent
          args: ["--appendonly", "yes", "--appendfsync", "always", "--save", "", "--dir", "/data",
                 "--maxmemory-policy", "noeviction"]
          ports:
            - name: redis
              containerPort: 6379
              protocol: TCP
          resources:
            requests:
              cpu: 250m
              memory: 256Mi
            limits:
              cpu: "1"
              memory: 512Mi
          readinessProbe:
            exec:
              command: ["redis-cli", "ping"]
            periodSeconds: 5
            timeoutSeconds: 3
          livenessProbe:
            tcpSocket:
              port: redis
            periodSeconds: 10
            timeoutSeconds: 3
          securityContext:
            readOnlyRootFilesystem: true
            allowPrivilegeEscalation: false
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: data
              mountPath: /data
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 2Gi
---
apiVersion: v1
kind: Service
metadata:
  name: clshade-redis
  labels:
    app.kubernetes.io/name: clshade
    app.kubernetes.io/component: queue
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/name: clshade
    app.kubernetes.io/component: queue
  ports:
    - name: redis
      port: 6379
      targetPort: redis
