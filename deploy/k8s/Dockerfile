# The image of deploy/k8s/values.yaml (README "Scaling out"): this package with its postgres and
# k8s extras, and torch 2.13.0 as PyPI ships it for Linux x86_64 (the CUDA build: the pods get a GPU).
# Not built here (no container runtime on the development machine).
#   docker build -f deploy/k8s/Dockerfile -t registry.example.com/tacit-pipeline:0.1.0 .
FROM python:3.11-slim
RUN apt-get update -qq && apt-get install -y -qq libusb-1.0-0 && rm -rf /var/lib/apt/lists/*
WORKDIR /opt/tacit
COPY pyproject.toml README.md ./
COPY tacit_pipeline tacit_pipeline
COPY policies policies
COPY assets assets
RUN pip install --no-cache-dir "torch==2.13.0" && pip install --no-cache-dir ".[postgres,k8s]"
