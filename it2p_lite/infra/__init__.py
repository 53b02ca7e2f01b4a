"""The course's infrastructure, which no lesson builds and every lesson stands on: what a path
is and the files' digests (``files``), text safe to print (``printable``), the question files'
safe unpickler (``safe_pickle``), image files decoded as a viewer shows them
(``image_files``) and the disk cache (``cache``). It imports nothing of the course but
``settings``."""
