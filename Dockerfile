# One image for the API and the worker (docker-compose.yml picks the command).
FROM python:3.11-slim-bookworm
RUN apt-get update && apt-get install -y --no-install-recommends libgl1 libgomp1 openfoam && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY pyproject.toml constraints.txt README.md ./
COPY src ./src
COPY services ./services
RUN pip install --no-cache-dir -c constraints.txt '.[service]'
ENV IVC_DATA_DIR=/data
EXPOSE 8000
CMD ["uvicorn", "services.api.main:app", "--host", "0.0.0.0", "--port", "8000"]
