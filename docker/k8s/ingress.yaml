# ingress-nginx in front of the Service, with the settings of docker/nginx.conf: TLS termination,
# request buffering, body size, timeouts, retries. Client header/body timeouts are controller-wide in
# ingress-nginx (its ConfigMap: client-header-timeout "10", client-body-timeout "30"); docs/deploy.md
# shows them. TLS: the certificate is the Secret clshade-tls, made outside the repository
# (kubectl create secret tls clshade-tls --cert=tls.crt --key=tls.key, or cert-manager); plain HTTP
# is answered with a 308 to https:// (ssl-redirect), never proxied (docs/deploy.md, "TLS").
apiVersion: networking.k8s.io/v1
kind: Ingress
metadata:
  name: clshade
  labels:
    app.kubernetes.io/name: clshade
  annotations:
    nginx.ingress.kubernetes.io/proxy-body-size: "512m"
    nginx.ingress.kubernetes.io/client-body-buffer-size: "1m"
    nginx.ingress.kubernetes.io/proxy-request-buffering: "on"
    nginx.ingress.kubernetes.io/proxy-buffering: "on"
    nginx.ingress.kubernetes.io/proxy-connect-timeout: "2"
    nginx.ingress.kubernetes.io/proxy-send-timeout: "60"
    nginx.ingress.kubernetes.io/proxy-read-timeout: "330"
    # Idempotent methods only (nginx's default for next-upstream).
    nginx.ingress.kubernetes.io/proxy-next-upstream: "error timeout http_502 http_503"
    nginx.ingress.kubernetes.io/proxy-next-upstream-tries: "3"
    nginx.ingress.kubernetes.io/ssl-redirect: "true"
spec:
  ingressClassName: nginx
  tls:
    - hosts:
        - clshade.example.com
      secretName: clshade-tls
  rules:
    - host: clshade.example.com
      http:
        paths:
          - path: /
            pathType: Prefix
            backend:
              service:
                name: clshade-server
                port:
                  name: http
---
# POST /v1/render is a pure function of its body, so it may be retried on another pod even after it
# was sent (non_idempotent); its own Ingress because ingress-nginx sets retries per Ingress object.
apiVersion: networking.k8s.io/v1
kind: Ingress
metadata:
  name: clshade-render
  labels:
    app.kubernetes.io/name: clshade
  annotations:
    nginx.ingress.kubernetes.io/proxy-body-size: "512m"
    nginx.ingress.kubernetes.io/client-body-buffer-size: "1m"
    nginx.ingress.kubernetes.io/proxy-request-buffering: "on"
    nginx.ingress.kubernetes.io/proxy-buffering: "on"
    nginx.ingress.kubernetes.io/proxy-connect-timeout: "2"
    nginx.ingress.kubernetes.io/proxy-send-timeout: "60"
    nginx.ingress.kubernetes.io/proxy-read-timeout: "330"
    nginx.ingress.kubernetes.io/proxy-next-upstream: "error timeout http_502 http_503 non_idempotent"
    nginx.ingress.kubernetes.io/proxy-next-upstream-tries: "3"
    nginx.ingress.kubernetes.io/ssl-redirect: "true"
spec:
  ingressClassName: nginx
  tls:
    - hosts:
        - clshade.example.com
      secretName: clshade-tls
  rules:
    - host: clshade.example.com
      http:
        paths:
          - path: /v1/render
            pathType: Exact
            backend:
              service:
                name: clshade-server
                port:
                  name: http
