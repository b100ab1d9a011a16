// The OpenAPI 3 description served at /v1/openapi.json (docs/api.md in prose).
#include "service/http_server.h"

namespace episodic::service {

namespace {
const char* kOpenApi = R"JSON({
  "openapi": "3.0.3",
  "info": {"title": "episodic serve", "version": "1",
           "description": "An episodic memory of video episodes: recall by clip, frames archive, still image or latent; memorise; browse; reconstruct and predict; act. See docs/api.md."},
  "components": {
    "securitySchemes": {"bearer": {"type": "http", "scheme": "bearer"},
                        "apiKey": {"type": "apiKey", "in": "header", "name": "X-Api-Key"}},
    "parameters": {
      "top": {"name": "top", "in": "query", "schema": {"type": "integer", "minimum": 1, "maximum": 1000, "default": 3}},
      "metric": {"name": "metric", "in": "query", "schema": {"type": "string", "enum": ["cosine", "euclidean"]}},
      "pca": {"name": "pca", "in": "query", "description": "none, K (plain PCA) or class-mean:K", "schema": {"type": "string"}},
      "score_threshold": {"name": "score_threshold", "in": "query", "description": "cosine: keep score >= t; euclidean: keep distance <= t", "schema": {"type": "number"}},
      "offset": {"name": "offset", "in": "query", "schema": {"type": "integer", "minimum": 0}},
      "label": {"name": "label", "in": "query", "description": "keep these labels (repeatable)", "schema": {"type": "string"}},
      "source": {"name": "source", "in": "query", "description": "keep sources starting with this", "schema": {"type": "string"}},
      "since": {"name": "since", "in": "query", "description": "keep episodes memorised at or after this ISO 8601 time", "schema": {"type": "string"}},
      "until": {"name": "until", "in": "query", "description": "keep episodes memorised up to this ISO 8601 time (prefix)", "schema": {"type": "string"}},
      "group_by": {"name": "group_by", "in": "query", "schema": {"type": "string", "enum": ["none", "source"]}},
      "robot": {"name": "robot", "in": "query", "description": "keep episodes this robot or site recorded", "schema": {"type": "string"}},
      "index": {"name": "index", "in": "query", "description": "exact, ivf, hnsw or auto (default: serve --index)", "schema": {"type": "string", "enum": ["exact", "ivf", "hnsw", "auto"]}},
      "id": {"name": "id", "in": "path", "required": true, "schema": {"type": "integer"}},
      "format": {"name": "format", "in": "query", "schema": {"type": "string", "enum": ["png", "webm"], "default": "png"}}
    },
    "schemas": {
      "Error": {"type": "object", "properties": {"error": {"type": "object", "properties": {
        "status": {"type": "integer"}, "code": {"type": "string"}, "message": {"type": "string"}}}}},
      "Episode": {"type": "object", "properties": {
        "id": {"type": "integer"}, "label": {"type": "string"}, "source": {"type": "string"},
        "clip_id": {"type": "string"}, "split": {"type": "string"},
        "start_s": {"type": "number", "nullable": true}, "end_s": {"type": "number", "nullable": true},
        "created_at": {"type": "string"}, "robot": {"type": "string"}, "url": {"type": "string"},
        "key_frames": {"type": "array", "items": {"type": "string"}}}},
      "Match": {"allOf": [{"$ref": "#/components/schemas/Episode"},
        {"type": "object", "properties": {"rank": {"type": "integer"}, "score": {"type": "number"}}}]},
      "RecallResult": {"type": "object", "properties": {
        "matches": {"type": "array", "items": {"$ref": "#/components/schemas/Match"}},
        "searched": {"type": "integer"}, "metric": {"type": "string"}, "pca": {"type": "string"}}},
      "Alert": {"type": "object", "properties": {
        "name": {"type": "string"}, "min_score": {"type": "number"}, "query": {"type": "string"},
        "created_at": {"type": "string"}, "model_fingerprint": {"type": "string"},
        "scope": {"type": "object", "properties": {"label": {"type": "string"}, "robot": {"type": "string"}, "source": {"type": "string"}}},
        "active": {"type": "boolean", "description": "false: encoded by another model than the memory's, never checked"},
        "url": {"type": "string"}}},
      "Upload": {"type": "object", "properties": {"file": {"type": "string", "format": "binary",
        "description": "video (webm, mp4, avi), still image (png, jpg, bmp) or frames archive (tar, tar.gz, zip)"}}}
    },
    "responses": {
      "Error": {"description": "JSON error", "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Error"}}}}
    }
  },
  "security": [{}, {"bearer": []}, {"apiKey": []}],
  "paths": {
    "/": {"get": {"summary": "The web page (docs/api.md, The web page)", "security": [], "responses": {"200": {"description": "HTML", "content": {"text/html": {}}}}}},
    "/health": {"get": {"summary": "The process answers", "security": [], "responses": {"200": {"description": "ok"}}}},
    "/ready": {"get": {"summary": "Model and memory loaded", "security": [], "responses": {"200": {"description": "ready"}, "503": {"description": "still loading"}}}},
    "/metrics": {"get": {"summary": "Prometheus text: requests and latency per endpoint, episodes, index size, model", "responses": {"200": {"description": "metrics"}}}},
    "/v1/memory": {"get": {"summary": "The memory's model, size and limits", "responses": {"200": {"description": "summary"}}}},
    "/v1/recall": {"post": {"summary": "Recall the episodes most like a clip, image or latent",
      "parameters": [{"$ref": "#/components/parameters/top"}, {"$ref": "#/components/parameters/metric"}, {"$ref": "#/components/parameters/pca"}, {"$ref": "#/components/parameters/score_threshold"}, {"$ref": "#/components/parameters/offset"}, {"$ref": "#/components/parameters/label"}, {"$ref": "#/components/parameters/source"}, {"$ref": "#/components/parameters/since"}, {"$ref": "#/components/parameters/until"}, {"$ref": "#/components/parameters/group_by"}, {"$ref": "#/components/parameters/robot"}, {"$ref": "#/components/parameters/index"}],
      "requestBody": {"content": {
        "multipart/form-data": {"schema": {"$ref": "#/components/schemas/Upload"}},
        "application/json": {"schema": {"type": "object", "properties": {"latent": {"type": "array", "items": {"type": "number"}}}}},
        "application/octet-stream": {"schema": {"type": "string", "format": "binary"}}}},
      "responses": {"200": {"description": "matches", "content": {"application/json": {"schema": {"$ref": "#/components/schemas/RecallResult"}}}},
                    "400": {"$ref": "#/components/responses/Error"}, "413": {"$ref": "#/components/responses/Error"},
                    "415": {"$ref": "#/components/responses/Error"}, "422": {"$ref": "#/components/responses/Error"}}}},
    "/v1/recall/batch": {"post": {"summary": "Several recalls against one state of the memory",
      "requestBody": {"content": {
        "application/json": {"schema": {"type": "object", "properties": {"queries": {"type": "array", "items": {"type": "object", "properties": {"latent": {"type": "array", "items": {"type": "number"}}}}}}}},
        "multipart/form-data": {"schema": {"type": "object", "properties": {"file": {"type": "array", "items": {"type": "string", "format": "binary"}}}}}}},
      "responses": {"200": {"description": "one result per query", "content": {"application/json": {"schema": {"type": "object", "properties": {"results": {"type": "array", "items": {"$ref": "#/components/schemas/RecallResult"}}}}}}}}}},
    "/v1/episodes": {
      "get": {"summary": "Episodes, paged and filtered",
        "parameters": [{"name": "offset", "in": "query", "schema": {"type": "integer"}}, {"name": "limit", "in": "query", "schema": {"type": "integer", "maximum": 1000}}, {"$ref": "#/components/parameters/label"}, {"$ref": "#/components/parameters/source"}, {"$ref": "#/components/parameters/since"}, {"$ref": "#/components/parameters/until"}],
        "responses": {"200": {"description": "a page"}}},
      "post": {"summary": "Memorise clips (idempotent on source and segment)",
        "requestBody": {"content": {"multipart/form-data": {"schema": {"type": "object", "properties": {
          "file": {"type": "array", "items": {"type": "string", "format": "binary"}},
          "label": {"type": "string"}, "source": {"type": "string", "description": "one per file"}, "clip_id": {"type": "string"},
          "start_s": {"type": "number"}, "end_s": {"type": "number"}, "metadata": {"type": "string", "description": "a JSON object"}}}}}},
        "responses": {"201": {"description": "stored"}, "200": {"description": "all already stored"}, "401": {"$ref": "#/components/responses/Error"}, "403": {"$ref": "#/components/responses/Error"}}}},
    "/v1/episodes/{id}": {
      "get": {"summary": "One episode (latent=true adds its latent)", "parameters": [{"$ref": "#/components/parameters/id"}, {"name": "latent", "in": "query", "schema": {"type": "boolean"}}],
        "responses": {"200": {"description": "the episode"}, "404": {"$ref": "#/components/responses/Error"}}},
      "delete": {"summary": "Remove an episode", "parameters": [{"$ref": "#/components/parameters/id"}],
        "responses": {"200": {"description": "removed"}, "404": {"$ref": "#/components/responses/Error"}}}},
    "/v1/episodes/{id}/frames/{k}.png": {"get": {"summary": "Key frame k as PNG",
      "parameters": [{"$ref": "#/components/parameters/id"}, {"name": "k", "in": "path", "required": true, "schema": {"type": "integer"}}],
      "responses": {"200": {"description": "PNG", "content": {"image/png": {}}}, "404": {"$ref": "#/components/responses/Error"}}}},
    "/v1/episodes/{id}/reconstruct": {"post": {"summary": "Decode the episode's frames from its latent",
      "parameters": [{"$ref": "#/components/parameters/id"}, {"$ref": "#/components/parameters/format"}],
      "responses": {"200": {"description": "frames side by side (PNG) or a video (WebM)", "content": {"image/png": {}, "video/webm": {}}}}}},
    "/v1/predict": {"post": {"summary": "Predict the frames that follow a stored episode (id) or an uploaded clip",
      "parameters": [{"name": "id", "in": "query", "schema": {"type": "integer"}}, {"$ref": "#/components/parameters/format"}],
      "requestBody": {"content": {"multipart/form-data": {"schema": {"$ref": "#/components/schemas/Upload"}}}},
      "responses": {"200": {"description": "frames (PNG) or a video (WebM)", "content": {"image/png": {}, "video/webm": {}}}}}},
    "/v1/act": {"post": {"summary": "A scene picture to a motion: the recalled episode, its trajectory adapted to the scene, and the picture",
      "parameters": [{"name": "object", "in": "query", "description": "x,y pixels", "schema": {"type": "string"}}, {"name": "object_box", "in": "query", "description": "x,y,w,h pixels", "schema": {"type": "string"}}, {"$ref": "#/components/parameters/pca"}],
      "requestBody": {"content": {"multipart/form-data": {"schema": {"$ref": "#/components/schemas/Upload"}}}},
      "responses": {"200": {"description": "plan JSON with 'picture' (data:image/png;base64)"}}}},
    "/v1/alerts": {
      "post": {"summary": "Save an alert: announce (event 'alert') every newly committed episode whose cosine with the query is >= min_score",
        "requestBody": {"content": {
          "multipart/form-data": {"schema": {"type": "object", "required": ["name", "min_score", "file"], "properties": {
            "file": {"type": "string", "format": "binary", "description": "the query: video, frames archive or still image"},
            "name": {"type": "string"}, "min_score": {"type": "number", "minimum": -1, "maximum": 1},
            "label": {"type": "string"}, "robot": {"type": "string"}, "source": {"type": "string", "description": "only sources starting with this"}}}},
          "application/json": {"schema": {"type": "object", "required": ["name", "min_score", "episode"], "properties": {
            "name": {"type": "string"}, "min_score": {"type": "number", "minimum": -1, "maximum": 1},
            "episode": {"type": "integer", "description": "the query: a stored episode's latent"},
            "label": {"type": "string"}, "robot": {"type": "string"}, "source": {"type": "string"}}}}}},
        "responses": {"201": {"description": "saved", "content": {"application/json": {"schema": {"type": "object", "properties": {"alert": {"$ref": "#/components/schemas/Alert"}}}}}},
                      "400": {"$ref": "#/components/responses/Error"}, "404": {"$ref": "#/components/responses/Error"},
                      "409": {"$ref": "#/components/responses/Error"}, "422": {"$ref": "#/components/responses/Error"}}},
      "get": {"summary": "The saved alerts",
        "responses": {"200": {"description": "alerts", "content": {"application/json": {"schema": {"type": "object", "properties": {"alerts": {"type": "array", "items": {"$ref": "#/components/schemas/Alert"}}}}}}}}}},
    "/v1/alerts/{name}": {"delete": {"summary": "Remove an alert",
      "parameters": [{"name": "name", "in": "path", "required": true, "schema": {"type": "string"}}],
      "responses": {"200": {"description": "removed"}, "404": {"$ref": "#/components/responses/Error"}}}},
    "/v1/events": {"get": {"summary": "Server-sent events: memorised and removed episodes, and alerts matched by new episodes",
      "responses": {"200": {"description": "text/event-stream", "content": {"text/event-stream": {}}}}}},
    "/v1/openapi.json": {"get": {"summary": "This description", "security": [], "responses": {"200": {"description": "OpenAPI 3"}}}}
  }
})JSON";
}  // namespace

const std::string& openapi_json() {
  static const std::string s = kOpenApi;
  return s;
}

}  // namespace episodic::service
