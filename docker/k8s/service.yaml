# In-cluster address of the replicas; the Ingress controller balances over its endpoints (ready pods).
apiVersion: v1
kind: Service
metadata:
  name: clshade-server
  labels:
    app.kubernetes.io/name: clshade
    app.kubernetes.io/component: server
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: clshade
    app.kubernetes.io/component: server
  ports:
    - name: http
      port: 80
      targetPort: http
      protocol: TCP
