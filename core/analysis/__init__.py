"""What a scene needs: measured features of its media, lights and view (scene_features.py)."""
