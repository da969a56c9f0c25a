"""Generated gRPC stubs of protos/coactive/v1/coactive.proto (regenerate: python -m service.api.generate)."""
