# The one shared piece of state: meshes, G-buffers, jobs and results. ReadWriteMany, so every replica
# mounts it (NFS, CephFS, EFS, Filestore... set storageClassName to such a class).
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: clshade-store
  labels:
    app.kubernetes.io/name: clshade
spec:
  accessModes:
    - ReadWriteMany
  # storageClassName: nfs-client
  resources:
    requests:
      storage: 50Gi
