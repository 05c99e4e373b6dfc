# A study spread over a Kubernetes Indexed Job: pod I runs every N-th point from the I-th
# (`study --shard I/N`, I = JOB_COMPLETION_INDEX, N = completions) into
# $STUDY_OUT/shard_I on a shared volume; the second Job joins the shards into
# $STUDY_OUT/merged, the same study.csv, row for row, as one unsharded run.
#
#   kubectl apply -f contrib/k8s/study-job.yaml            # both Jobs; merge waits for shards
#   kubectl wait --for=condition=complete job/interreflect-study-merge --timeout=24h
#
# The image holds the interreflect binary; the volume `study` holds the spec, its scene and
# targets, and receives the results. A pod that is restarted resumes from the points its
# shard had written. SHARDS must equal `completions`.
apiVersion: batch/v1
kind: Job
metadata:
  name: interreflect-study
spec:
  completionMode: Indexed
  completions: 4
  parallelism: 4
  backoffLimit: 8
  template:
    spec:
      restartPolicy: OnFailure
      containers:
        - name: shard
          image: interreflect:latest
          command:
            - /bin/sh
            - -c
            - >-
              exec "${INTERREFLECT:-interreflect}" study "$STUDY_SPEC"
              --shard "$JOB_COMPLETION_INDEX/$SHARDS"
              --out "$STUDY_OUT/shard_$JOB_COMPLETION_INDEX"
          env:
            - name: STUDY_SPEC
              value: /study/studies/led-count.ron
            - name: STUDY_OUT
              value: /study/results/led-count
            - name: SHARDS
              value: "4"
          resources:
            requests:
              cpu: "4"
              memory: 8Gi
          volumeMounts:
            - name: study
              mountPath: /study
      volumes:
        - name: study
          persistentVolumeClaim:
            claimName: interreflect-study
---
# The merge: waits until every shard has written its study.json, then joins them.
apiVersion: batch/v1
kind: Job
metadata:
  name: interreflect-study-merge
spec:
  backoffLimit: 2
  template:
    spec:
      restartPolicy: OnFailure
      containers:
        - name: merge
          image: interreflect:latest
          command:
            - /bin/sh
            - -c
            - >-
              i=0; dirs="";
              while [ "$i" -lt "$SHARDS" ]; do
              until [ -f "$STUDY_OUT/shard_$i/study.json" ]; do sleep 30; done;
              dirs="$dirs $STUDY_OUT/shard_$i"; i=$((i + 1));
              done;
              exec "${INTERREFLECT:-interreflect}" study merge $dirs --out "$STUDY_OUT/merged"
          env:
            - name: STUDY_OUT
              value: /study/results/led-count
            - name: SHARDS
              value: "4"
          volumeMounts:
            - name: study
              mountPath: /study
      volumes:
        - name: study
          persistentVolumeClaim:
            claimName: interreflect-study
