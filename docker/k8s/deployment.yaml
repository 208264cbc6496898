# clshade-server replicas. Stateless apart from the shared store (pvc.yaml, ReadWriteMany) and the
# jobs' Redis (redis.yaml): any pod can answer any request, and every pod renders every job's frames. Sizing: the entrypoint derives workers and PoCL threads from the limits.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: clshade-server
  labels:
    app.kubernetes.io/name: clshade
    app.kubernetes.io/component: server
spec:
  replicas: 3
  revisionHistoryLimit: 5
  selector:
    matchLabels:
      app.kubernetes.io/name: clshade
      app.kubernetes.io/component: server
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxUnavailable: 0
      maxSurge: 1
  template:
    metadata:
      labels:
        app.kubernetes.io/name: clshade
        app.kubernetes.io/component: server
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "8080"
        prometheus.io/path: /metrics
    spec:
      # preStop (5 s) + the server's grace (--grace-s 30) + margin; after this the kubelet SIGKILLs.
      terminationGracePeriodSeconds: 45
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      topologySpreadConstraints:
        - maxSkew: 1
          topologyKey: kubernetes.io/hostname
          whenUnsatisfiable: ScheduleAnyway
          labelSelector:
            matchLabels:
              app.kubernetes.io/name: clshade
              app.kubernetes.io/component: server
      containers:
        - name: server
          image: localhost/clshade:latest
          imagePullPolicy: IfNotPresent
          env:
            - name: CLSHADE_LISTEN
              value: 0.0.0.0:8080
            - name: CLSHADE_STORE
              value: /var/lib/clshade/store
            - name: CLSHADE_GRACE_S
              value: "30"
            # Who may call (docs/api.md, "Access"): hashes only, from the Secret clshade-api-keys
            # (kubectl create secret generic clshade-api-keys --from-file=api-keys.json). Without a
            # key file the server refuses to listen on 0.0.0.0.
            - name: CLSHADE_API_KEYS
              value: /etc/clshade/keys/api-keys.json
            # The ingress controller's pods: their X-Forwarded-For names the client (throttle, logs),
            # their X-Forwarded-Proto the scheme. Narrow this to your cluster's pod CIDR.
            - name: CLSHADE_TRUSTED_PROXIES
              value: 10.0.0.0/8
            # Jobs spread over every pod through Redis (redis.yaml); each pod is one replica name.
            - name: CLSHADE_QUEUE
              value: redis://clshade-redis-0.clshade-redis:6379/0
            - name: CLSHADE_QUEUE_LEASE_S
              value: "60"
            - name: CLSHADE_REPLICA_NAME
              valueFrom:
                fieldRef:
                  fieldPath: metadata.name
          ports:
            - name: http
              containerPort: 8080
              protocol: TCP
          # Guaranteed QoS: requests = limits, so the cgroup limits the entrypoint reads are the
          # scheduler's numbers (2 CPUs -> 2 workers; see docs/deploy.md for the cost per frame).
          resources:
            requests:
              cpu: "2"
              memory: 2Gi
            limits:
              cpu: "2"
              memory: 2Gi
          # Kernel build and warm-up happen before /readyz turns 200 (seconds with the baked cache).
          startupProbe:
            httpGet:
              path: /healthz
              port: http
            periodSeconds: 5
            failureThreshold: 60
          readinessProbe:
            httpGet:
              path: /readyz
              port: http
            periodSeconds: 5
            timeoutSeconds: 3
            failureThreshold: 2
          livenessProbe:
            httpGet:
              path: /healthz
              port: http
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 3
          lifecycle:
            # Endpoints are removed asynchronously: keep serving until the Service and the Ingress
            # have stopped sending new requests, then SIGTERM starts the drain.
            preStop:
              exec:
                command: ["sleep", "5"]
          securityContext:
            readOnlyRootFilesystem: true
            allowPrivilegeEscalation: false
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: api-keys
              mountPath: /etc/clshade/keys
              readOnly: true
            - name: store
              mountPath: /var/lib/clshade/store
            - name: pocl-cache
              mountPath: /var/cache/clshade
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: api-keys
          secret:
            secretName: clshade-api-keys
        - name: store
          persistentVolumeClaim:
            claimName: clshade-store
        - name: pocl-cache
          emptyDir:
            sizeLimit: 512Mi
        - name: tmp
          emptyDir:
            sizeLimit: 1Gi
