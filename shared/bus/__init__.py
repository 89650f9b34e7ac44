"""The bus block: message models, the key-expression registry, the zenoh session helper, fuzz payloads."""
