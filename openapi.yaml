openapi: 3.1.0
info:
  title: undistort
  description: 'Camera profiles with versioned calibrations, calibration jobs, `cv2.remap`

    tables, corrected images and points. Errors are `{"error": code, "detail": text}`.

    '
  version: 1.0.0
paths:
  /cameras:
    post:
      tags:
      - cameras
      summary: Create Camera
      operationId: create_camera_cameras_post
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/CameraCreate'
      responses:
        '201':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/CameraPublic'
        '409':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Conflict
        '422':
          content: &id001
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Unprocessable Entity
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
        '400':
          description: the body cannot be parsed
          content: *id001
        '408':
          description: the body did not arrive in time
          content: *id001
        '413':
          description: the body is over the route's limit
          content: *id001
      x-required-role: write
      security:
      - bearer: []
    get:
      tags:
      - cameras
      summary: List Cameras
      description: 'The cameras by id, a page at a time (``Link: rel="next"`` while there may be more).'
      operationId: list_cameras_cameras_get
      parameters:
      - name: limit
        in: query
        required: false
        schema:
          type: integer
          maximum: 1000
          minimum: 1
          description: page size
          default: 100
          title: Limit
        description: page size
      - name: offset
        in: query
        required: false
        schema:
          type: integer
          maximum: 2147483647
          minimum: 0
          description: items to skip
          default: 0
          title: Offset
        description: items to skip
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                type: array
                items:
                  $ref: '#/components/schemas/CameraPublic'
                title: Response List Cameras Cameras Get
        '422':
          description: Validation Error
          content: *id001
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
      x-required-role: read
      security:
      - bearer: []
  /cameras/{camera_id}:
    get:
      tags:
      - cameras
      summary: Get Camera
      operationId: get_camera_cameras__camera_id__get
      parameters:
      - name: camera_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: camera id
          title: Camera Id
        description: camera id
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/CameraPublic'
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
      x-required-role: read
      security:
      - bearer: []
    delete:
      tags:
      - cameras
      summary: Delete Camera
      description: 'Delete the camera with its profiles and calibrations; its running jobs are stopped

        (their servers see them gone within ``UNDISTORT_JOB_POLL_SECONDS``).'
      operationId: delete_camera_cameras__camera_id__delete
      parameters:
      - name: camera_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: camera id
          title: Camera Id
        description: camera id
      responses:
        '204':
          description: Successful Response
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
      x-required-role: admin
      security:
      - bearer: []
  /cameras/{camera_id}/profile:
    get:
      tags:
      - profiles
      summary: Get Profile
      description: 'The profile: JSON as ``undistort calibrate --out`` writes it, or OpenCV / ROS YAML.'
      operationId: get_profile_cameras__camera_id__profile_get
      parameters:
      - name: camera_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: camera id
          title: Camera Id
        description: camera id
      - name: version
        in: query
        required: false
        schema:
          anyOf:
          - type: integer
            maximum: 2147483647
            minimum: 1
          - type: 'null'
          description: 'profile version (default: the active one)'
          title: Version
        description: 'profile version (default: the active one)'
      - name: format
        in: query
        required: false
        schema:
          enum:
          - json
          - opencv-yaml
          - ros-yaml
          type: string
          default: json
          title: Format
      - name: approximate
        in: query
        required: false
        schema:
          type: boolean
          description: 'YAML of a lens OpenCV cannot express (piecewise, r1r2, piecewise-theta): the closest
            OpenCV model fitted over the valid image area (fisheye for a wide-angle lens); JSON of a kannala-brandt
            lens: the closest piecewise-theta one (closed-form inverse); as `undistort export --approximate`;
            its deviation is in X-Approximation-Max-Px / -RMS-Px'
          default: false
          title: Approximate
        description: 'YAML of a lens OpenCV cannot express (piecewise, r1r2, piecewise-theta): the closest
          OpenCV model fitted over the valid image area (fisheye for a wide-angle lens); JSON of a kannala-brandt
          lens: the closest piecewise-theta one (closed-form inverse); as `undistort export --approximate`;
          its deviation is in X-Approximation-Max-Px / -RMS-Px'
      - name: max_deviation_px
        in: query
        required: false
        schema:
          type: number
          maximum: 1000
          exclusiveMinimum: 0
          description: refuse an approximation deviating more (px)
          default: 0.05
          title: Max Deviation Px
        description: refuse an approximation deviating more (px)
      - name: if-none-match
        in: header
        required: false
        schema:
          anyOf:
          - type: string
          - type: 'null'
          title: If-None-Match
      responses:
        '200':
          description: the profile document
          content:
            application/json:
              schema: {}
            application/yaml:
              schema:
                type: string
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '304':
          description: not modified (If-None-Match matched the ETag)
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
      x-required-role: read
      security:
      - bearer: []
    put:
      tags:
      - profiles
      summary: Put Profile
      description: 'Import a profile (our JSON, OpenCV or ROS YAML) as the camera''s new active version.


        It is checked as every profile read from outside (422 naming what is implausible:

        size, camera, skew, lens, covariance, an out-of-range number, YAML anchors); its

        quality figures are left out, as an imported profile has no quality-gate verdict of

        this service (``warnings`` says so). The same profile imported again is not a new

        version: the answer is 200 with the version that holds it, made active (201 for a

        new version).'
      operationId: put_profile_cameras__camera_id__profile_put
      parameters:
      - name: camera_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: camera id
          title: Camera Id
        description: camera id
      - name: format
        in: query
        required: false
        schema:
          anyOf:
          - enum:
            - json
            - opencv-yaml
            - ros-yaml
            type: string
          - type: 'null'
          description: 'default: detected'
          title: Format
        description: 'default: detected'
      responses:
        '201':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ProfileVersionPublic'
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '200':
          description: 'the camera already has a version with this very profile: that version, made active
            (no new version)'
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ProfileVersionPublic'
        '409':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Conflict
        '413':
          content: *id001
          description: Request Entity Too Large
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
        '400':
          description: the body cannot be parsed
          content: *id001
        '408':
          description: the body did not arrive in time
          content: *id001
      requestBody:
        required: true
        content:
          application/json:
            schema:
              type: object
              description: an undistort profile
          application/yaml:
            schema:
              type: string
              description: OpenCV or ROS YAML
      x-required-role: write
      security:
      - bearer: []
  /cameras/{camera_id}/profile/versions:
    get:
      tags:
      - profiles
      summary: List Versions
      description: 'The camera''s profile versions, oldest first, a page at a time (``Link: rel="next"``).'
      operationId: list_versions_cameras__camera_id__profile_versions_get
      parameters:
      - name: camera_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: camera id
          title: Camera Id
        description: camera id
      - name: limit
        in: query
        required: false
        schema:
          type: integer
          maximum: 1000
          minimum: 1
          description: page size
          default: 100
          title: Limit
        description: page size
      - name: offset
        in: query
        required: false
        schema:
          type: integer
          maximum: 2147483647
          minimum: 0
          description: items to skip
          default: 0
          title: Offset
        description: items to skip
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                type: array
                items:
                  $ref: '#/components/schemas/ProfileVersionPublic'
                title: Response List Versions Cameras  Camera Id  Profile Versions Get
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
      x-required-role: read
      security:
      - bearer: []
  /cameras/{camera_id}/profile/activate:
    post:
      tags:
      - profiles
      summary: Activate
      description: Make ``version`` the active one (roll back or forward).
      operationId: activate_cameras__camera_id__profile_activate_post
      parameters:
      - name: camera_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: camera id
          title: Camera Id
        description: camera id
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/ActivateRequest'
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ProfileVersionPublic'
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '409':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Conflict
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
        '400':
          description: the body cannot be parsed
          content: *id001
        '408':
          description: the body did not arrive in time
          content: *id001
        '413':
          description: the body is over the route's limit
          content: *id001
      x-required-role: write
      security:
      - bearer: []
  /cameras/{camera_id}/calibrations:
    post:
      tags:
      - calibrations
      summary: Create Calibration
      description: Store the inputs and queue a calibration; poll ``GET /calibrations/{cid}``.
      operationId: create_calibration_cameras__camera_id__calibrations_post
      parameters:
      - name: camera_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: camera id
          title: Camera Id
        description: camera id
      requestBody:
        content:
          multipart/form-data:
            schema:
              $ref: '#/components/schemas/Body_create_calibration_cameras__camera_id__calibrations_post'
      responses:
        '202':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/CalibrationAccepted'
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '413':
          content: *id001
          description: Request Entity Too Large
        '429':
          description: the camera has too many live jobs (Retry-After)
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '503':
          description: the queue is full or the database is down
          content: *id001
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '400':
          description: the body cannot be parsed
          content: *id001
        '408':
          description: the body did not arrive in time
          content: *id001
      x-required-role: write
      security:
      - bearer: []
    get:
      tags:
      - calibrations
      summary: List Calibrations
      description: 'The camera''s calibrations, oldest first, a page at a time (``Link: rel="next"``).'
      operationId: list_calibrations_cameras__camera_id__calibrations_get
      parameters:
      - name: camera_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: camera id
          title: Camera Id
        description: camera id
      - name: limit
        in: query
        required: false
        schema:
          type: integer
          maximum: 1000
          minimum: 1
          description: page size
          default: 100
          title: Limit
        description: page size
      - name: offset
        in: query
        required: false
        schema:
          type: integer
          maximum: 2147483647
          minimum: 0
          description: items to skip
          default: 0
          title: Offset
        description: items to skip
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                type: array
                items:
                  $ref: '#/components/schemas/CalibrationSummary'
                title: Response List Calibrations Cameras  Camera Id  Calibrations Get
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
      x-required-role: read
      security:
      - bearer: []
  /calibrations/{calibration_id}:
    get:
      tags:
      - calibrations
      summary: Get Calibration
      operationId: get_calibration_calibrations__calibration_id__get
      parameters:
      - name: calibration_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[0-9a-f]{32}$
          description: calibration id
          title: Calibration Id
        description: calibration id
      - name: arrays
        in: query
        required: false
        schema:
          type: boolean
          description: include the per-point arrays (corners, residuals, outlier flags) of every fit;
            large
          default: false
          title: Arrays
        description: include the per-point arrays (corners, residuals, outlier flags) of every fit; large
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/CalibrationPublic'
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
      x-required-role: read
      security:
      - bearer: []
  /calibrations/{calibration_id}/retry:
    post:
      tags:
      - calibrations
      summary: Retry Calibration
      description: Queue a failed or cancelled calibration again, from its stored inputs.
      operationId: retry_calibration_calibrations__calibration_id__retry_post
      parameters:
      - name: calibration_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[0-9a-f]{32}$
          description: calibration id
          title: Calibration Id
        description: calibration id
      responses:
        '202':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/CalibrationAccepted'
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '409':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Conflict
        '429':
          description: the camera has too many live jobs (Retry-After)
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '503':
          description: the queue is full or the database is down
          content: *id001
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
      x-required-role: write
      security:
      - bearer: []
  /calibrations/{calibration_id}/cancel:
    post:
      tags:
      - calibrations
      summary: Cancel Calibration
      description: 'Cancel a queued or running calibration; its worker is stopped (on whichever server

        runs it) within ``UNDISTORT_JOB_POLL_SECONDS``, and nothing of it is stored.'
      operationId: cancel_calibration_calibrations__calibration_id__cancel_post
      parameters:
      - name: calibration_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[0-9a-f]{32}$
          description: calibration id
          title: Calibration Id
        description: calibration id
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/CalibrationPublic'
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '409':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Conflict
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
      x-required-role: write
      security:
      - bearer: []
  /cameras/{camera_id}/uncertainty:
    get:
      tags:
      - checks
      summary: Get Uncertainty
      description: 'Projection uncertainty at infinity (1 sigma, worst direction, px) over a grid.


        Beside it, ``model_error``: the model''s own error, which the noise-only sigma does

        not include, measured by the other candidate models of the version''s calibration

        (a ``model=all`` comparison); "not measured (no candidate fits)" without them.


        422 when the profile carries no covariance (imported from YAML, older than

        covariances, or one stored before the import''s checks that fails them).'
      operationId: get_uncertainty_cameras__camera_id__uncertainty_get
      parameters:
      - name: camera_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: camera id
          title: Camera Id
        description: camera id
      - name: width
        in: query
        required: false
        schema:
          anyOf:
          - type: integer
            maximum: 100000
            minimum: 1
          - type: 'null'
          title: Width
      - name: height
        in: query
        required: false
        schema:
          anyOf:
          - type: integer
            maximum: 100000
            minimum: 1
          - type: 'null'
          title: Height
      - name: grid
        in: query
        required: false
        schema:
          type: string
          pattern: ^[0-9]{1,4}x[0-9]{1,4}$
          description: COLUMNSxROWS
          default: 64x36
          title: Grid
        description: COLUMNSxROWS
      - name: version
        in: query
        required: false
        schema:
          anyOf:
          - type: integer
            maximum: 2147483647
            minimum: 1
          - type: 'null'
          description: 'profile version (default: the active one)'
          title: Version
        description: 'profile version (default: the active one)'
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/UncertaintyPublic'
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
      x-required-role: read
      security:
      - bearer: []
  /cameras/{camera_id}/verify:
    post:
      tags:
      - checks
      summary: Post Verify
      description: 'Check a running camera: fit only the board poses with the profile fixed.


        The verdict (``rule: model``, the default) compares the residuals with what the

        profile''s calibration predicts, its noise level and parameter uncertainty: ``fail``

        when they differ at confidence ``1 - alpha``, ``inconclusive`` when the views are too

        few or too weak to tell, else ``pass``; with the estimated change of the projection

        over the calibration''s data region and the image regions that disagree

        (``drift``). With ``max_rms_px`` (``rule: max_rms``) it is ``pass`` when the RMS

        over all points is at most that.

        The check is stored with its time (``GET /cameras/{id}/verifications``).


        Up to ``UNDISTORT_VERIFY_SYNC_MAX_IMAGES`` images or views (and

        ``UNDISTORT_VERIFY_SYNC_MAX_PIXELS`` pixels) the check is answered at once

        (201), while one of the server''s ``UNDISTORT_JOB_WORKERS`` slots is free (they are

        shared with the running jobs; with none free the check is queued as below). A larger one, up to
        ``UNDISTORT_VERIFY_MAX_IMAGES``, is stored and

        queued as a job (202, its state in the body and a ``Location`` to poll,

        ``GET /cameras/{id}/verifications/{vid}``), under the queue''s bounds of the

        calibrations (429, 503 with ``Retry-After``). Everything is checked before

        anything is stored.'
      operationId: post_verify_cameras__camera_id__verify_post
      parameters:
      - name: camera_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: camera id
          title: Camera Id
        description: camera id
      requestBody:
        content:
          multipart/form-data:
            schema:
              $ref: '#/components/schemas/Body_post_verify_cameras__camera_id__verify_post'
      responses:
        '201':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/VerificationPublic'
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '202':
          description: 'too large to answer at once: queued as a job; poll the Location (GET /cameras/{id}/verifications/{vid})'
          headers:
            Location:
              description: the verification's URL
              schema:
                type: string
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/VerificationJobPublic'
        '413':
          description: over UNDISTORT_VERIFY_MAX_IMAGES or a job bound
          content: *id001
        '429':
          description: the camera has too many live jobs (Retry-After)
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '503':
          description: the queue is full or the database is down
          content: *id001
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '400':
          description: the body cannot be parsed
          content: *id001
        '408':
          description: the body did not arrive in time
          content: *id001
      x-required-role: write
      security:
      - bearer: []
  /cameras/{camera_id}/verifications:
    get:
      tags:
      - checks
      summary: List Verifications
      description: The camera's drift checks, newest first.
      operationId: list_verifications_cameras__camera_id__verifications_get
      parameters:
      - name: camera_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: camera id
          title: Camera Id
        description: camera id
      - name: limit
        in: query
        required: false
        schema:
          type: integer
          maximum: 500
          minimum: 1
          default: 100
          title: Limit
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                type: array
                items:
                  $ref: '#/components/schemas/VerificationPublic'
                title: Response List Verifications Cameras  Camera Id  Verifications Get
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
      x-required-role: read
      security:
      - bearer: []
  /cameras/{camera_id}/verifications/{verification_id}:
    get:
      tags:
      - checks
      summary: Get Verification
      description: 'One verification: its job''s state while queued or running (and how it ended),

        with the check (``verification``, the body of a synchronous ``POST /verify``)

        once it succeeded. A check answered at once reads succeeded, without a job.'
      operationId: get_verification_cameras__camera_id__verifications__verification_id__get
      parameters:
      - name: camera_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: camera id
          title: Camera Id
        description: camera id
      - name: verification_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[0-9a-f]{32}$
          description: verification (or its job's) id
          title: Verification Id
        description: verification (or its job's) id
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/VerificationJobPublic'
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
      x-required-role: read
      security:
      - bearer: []
  /cameras/{camera_id}/verifications/{verification_id}/cancel:
    post:
      tags:
      - checks
      summary: Cancel Verification
      description: Cancel a queued or running verification job (its worker stops, nothing is stored).
      operationId: cancel_verification_cameras__camera_id__verifications__verification_id__cancel_post
      parameters:
      - name: camera_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: camera id
          title: Camera Id
        description: camera id
      - name: verification_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[0-9a-f]{32}$
          description: verification (or its job's) id
          title: Verification Id
        description: verification (or its job's) id
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/VerificationJobPublic'
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '409':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Conflict
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
      x-required-role: write
      security:
      - bearer: []
  /cameras/{camera_id}/verifications/{verification_id}/retry:
    post:
      tags:
      - checks
      summary: Retry Verification
      description: Queue a failed or cancelled verification job again, from its stored inputs.
      operationId: retry_verification_cameras__camera_id__verifications__verification_id__retry_post
      parameters:
      - name: camera_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: camera id
          title: Camera Id
        description: camera id
      - name: verification_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[0-9a-f]{32}$
          description: verification (or its job's) id
          title: Verification Id
        description: verification (or its job's) id
      responses:
        '202':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/VerificationJobPublic'
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '409':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Conflict
        '429':
          description: the camera has too many live jobs (Retry-After)
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '503':
          description: the queue is full or the database is down
          content: *id001
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
      x-required-role: write
      security:
      - bearer: []
  /cameras/{camera_id}/diff:
    get:
      tags:
      - checks
      summary: Get Diff
      description: 'How differently two versions project, after the best-fitting rotation (px).


        As ``mrcal-show-projection-diff``: median, p95 and max over the image where

        both are valid, the same over the region both calibrations'' data cover, and

        the grid.'
      operationId: get_diff_cameras__camera_id__diff_get
      parameters:
      - name: camera_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: camera id
          title: Camera Id
        description: camera id
      - name: from
        in: query
        required: false
        schema:
          anyOf:
          - type: integer
            maximum: 2147483647
            minimum: 1
          - type: 'null'
          description: 'default: the version `to` replaced'
          title: From
        description: 'default: the version `to` replaced'
      - name: to
        in: query
        required: false
        schema:
          anyOf:
          - type: integer
            maximum: 2147483647
            minimum: 1
          - type: 'null'
          description: 'profile version (default: the active one)'
          title: To
        description: 'profile version (default: the active one)'
      - name: width
        in: query
        required: false
        schema:
          anyOf:
          - type: integer
            maximum: 100000
            minimum: 1
          - type: 'null'
          title: Width
      - name: height
        in: query
        required: false
        schema:
          anyOf:
          - type: integer
            maximum: 100000
            minimum: 1
          - type: 'null'
          title: Height
      - name: grid
        in: query
        required: false
        schema:
          type: string
          pattern: ^[0-9]{1,4}x[0-9]{1,4}$
          description: COLUMNSxROWS
          default: 60x40
          title: Grid
        description: COLUMNSxROWS
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/DiffPublic'
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
      x-required-role: read
      security:
      - bearer: []
  /cameras/{camera_id}/diff/heatmap:
    get:
      tags:
      - checks
      summary: Get Diff Heatmap
      description: The difference of ``GET /diff`` as a heatmap (the report's figure), PNG.
      operationId: get_diff_heatmap_cameras__camera_id__diff_heatmap_get
      parameters:
      - name: camera_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: camera id
          title: Camera Id
        description: camera id
      - name: from
        in: query
        required: false
        schema:
          anyOf:
          - type: integer
            maximum: 2147483647
            minimum: 1
          - type: 'null'
          description: 'default: the version `to` replaced'
          title: From
        description: 'default: the version `to` replaced'
      - name: to
        in: query
        required: false
        schema:
          anyOf:
          - type: integer
            maximum: 2147483647
            minimum: 1
          - type: 'null'
          description: 'profile version (default: the active one)'
          title: To
        description: 'profile version (default: the active one)'
      responses:
        '200':
          description: a PNG heatmap
          content:
            image/png: {}
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
      x-required-role: read
      security:
      - bearer: []
  /cameras/{camera_id}/maps:
    get:
      tags:
      - maps
      summary: Get Maps
      description: 'The maps of the active (or given) profile version for ``cv2.remap``.


        A size other than the profile''s is the camera''s image resized to it (the

        intrinsics are scaled; the lens model is unchanged); one of another aspect ratio

        is answered with a ``Warning`` header. Each representation (``format``, or

        ``Accept``) has its own ETag.'
      operationId: get_maps_cameras__camera_id__maps_get
      parameters:
      - name: camera_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: camera id
          title: Camera Id
        description: camera id
      - name: width
        in: query
        required: false
        schema:
          anyOf:
          - type: integer
            maximum: 32767
            minimum: 1
          - type: 'null'
          description: 'default: the profile''s'
          title: Width
        description: 'default: the profile''s'
      - name: height
        in: query
        required: false
        schema:
          anyOf:
          - type: integer
            maximum: 32767
            minimum: 1
          - type: 'null'
          description: 'default: the profile''s'
          title: Height
        description: 'default: the profile''s'
      - name: alpha
        in: query
        required: false
        schema:
          anyOf:
          - type: number
            maximum: 1.0
            minimum: 0.0
          - type: 'null'
          description: 'free scaling; default: keep A'
          title: Alpha
        description: 'free scaling; default: keep A'
      - name: direction
        in: query
        required: false
        schema:
          enum:
          - undistort
          - distort
          type: string
          default: undistort
          title: Direction
      - name: map_type
        in: query
        required: false
        schema:
          enum:
          - float32
          - fixed16
          type: string
          default: float32
          title: Map Type
      - name: version
        in: query
        required: false
        schema:
          anyOf:
          - type: integer
            maximum: 2147483647
            minimum: 1
          - type: 'null'
          description: 'profile version (default: the active one)'
          title: Version
        description: 'profile version (default: the active one)'
      - name: format
        in: query
        required: false
        schema:
          anyOf:
          - enum:
            - npz
            - bin
            type: string
          - type: 'null'
          description: 'npz (numpy) or bin (the binary maps format, application/vnd.undistort.maps); default:
            the Accept header''s choice, else npz'
          title: Format
        description: 'npz (numpy) or bin (the binary maps format, application/vnd.undistort.maps); default:
          the Accept header''s choice, else npz'
      - name: if-none-match
        in: header
        required: false
        schema:
          anyOf:
          - type: string
          - type: 'null'
          title: If-None-Match
      responses:
        '200':
          description: 'numpy .npz with map1, map2, camera_matrix, roi (application/octet-stream), or
            the binary maps format (application/vnd.undistort.maps, little-endian; docs/maps.md, ''The
            binary maps format''):


            | offset | size | type | field |

            | --- | --- | --- | --- |

            | 0 | 8 | bytes | magic `UNDMAPS\0` |

            | 8 | 4 | uint32 | format version, 1 |

            | 12 | 4 | uint32 | header size, 256: the offset of `map1` |

            | 16 | 4 | uint32 | CRC-32 (zlib''s, IEEE) of the whole file with these 4 bytes zero |

            | 20 | 4 | uint32 | profile version |

            | 24 | 4 | uint32 | width W |

            | 28 | 4 | uint32 | height H |

            | 32 | 4 | int32 | OpenCV type of `map1`: 5 `CV_32FC1` (float32), 11 `CV_16SC2` (fixed16)
            |

            | 36 | 4 | int32 | OpenCV type of `map2`: 5 `CV_32FC1` (float32), 2 `CV_16UC1` (fixed16) |

            | 40 | 8 | uint64 | bytes of `map1` (W·H·4) |

            | 48 | 8 | uint64 | bytes of `map2` (W·H·4 float32, W·H·2 fixed16) |

            | 56 | 16 | 4 × int32 | ROI `x, y, w, h` |

            | 72 | 72 | 9 × float64 | camera matrix of the corrected image, row-major |

            | 144 | 16 | ASCII, NUL-padded | map type: `float32` or `fixed16` |

            | 160 | 16 | ASCII, NUL-padded | direction: `undistort` or `distort` |

            | 176 | 8 | float64 | `alpha`; NaN when none was asked (the profile''s camera matrix kept)
            |

            | 184 | 8 | — | reserved, zero |

            | 192 | 64 | ASCII, NUL-padded | the answer''s ETag, quotes included |

            | 256 | `map1` bytes | table | `map1`: float32 x (H×W) or int16 (x, y) pairs (H×W×2) |

            | 256 + `map1` bytes | `map2` bytes | table | `map2`: float32 y (H×W) or uint16 indices (H×W)
            |

            '
          content:
            application/octet-stream:
              schema:
                type: string
                format: binary
            application/vnd.undistort.maps:
              schema:
                type: string
                format: binary
          headers:
            X-Covered-Field:
              description: 'the field the profile is trusted over: how far from the axis the calibration''s
                corners reached beside the image corners'' angle (ASCII, one line), or ''not known'''
              schema:
                type: string
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '304':
          description: not modified (If-None-Match matched the ETag)
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
      x-required-role: read
      security:
      - bearer: []
  /cameras/{camera_id}/undistort:
    post:
      tags:
      - images
      summary: Undistort
      description: Correct one image with the active (or given) profile version.
      operationId: undistort_cameras__camera_id__undistort_post
      parameters:
      - name: camera_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: camera id
          title: Camera Id
        description: camera id
      - name: alpha
        in: query
        required: false
        schema:
          anyOf:
          - type: number
            maximum: 1.0
            minimum: 0.0
          - type: 'null'
          description: 'free scaling; default: keep A'
          title: Alpha
        description: 'free scaling; default: keep A'
      - name: interpolation
        in: query
        required: false
        schema:
          enum:
          - nearest
          - linear
          - cubic
          - lanczos4
          - lanczos
          type: string
          default: linear
          title: Interpolation
      - name: format
        in: query
        required: false
        schema:
          anyOf:
          - enum:
            - png
            - jpeg
            type: string
          - type: 'null'
          description: 'default: jpeg for a JPEG, else png'
          title: Format
        description: 'default: jpeg for a JPEG, else png'
      - name: quality
        in: query
        required: false
        schema:
          type: integer
          maximum: 100
          minimum: 1
          description: JPEG quality
          default: 95
          title: Quality
        description: JPEG quality
      - name: version
        in: query
        required: false
        schema:
          anyOf:
          - type: integer
            maximum: 2147483647
            minimum: 1
          - type: 'null'
          description: 'profile version (default: the active one)'
          title: Version
        description: 'profile version (default: the active one)'
      responses:
        '200':
          description: the corrected image, of the raw image's size (another size than the profile's scales
            its intrinsics, as the maps' width and height; another aspect ratio adds a Warning header);
            X-Camera-Matrix (JSON rows) and X-ROI (JSON [x, y, w, h]) give its camera matrix and valid
            region
          content:
            image/png:
              schema:
                type: string
                format: binary
            image/jpeg:
              schema:
                type: string
                format: binary
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '413':
          content: *id001
          description: Request Entity Too Large
        '415':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Unsupported Media Type
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
        '400':
          description: the body cannot be parsed
          content: *id001
        '408':
          description: the body did not arrive in time
          content: *id001
      requestBody:
        required: true
        content:
          image/jpeg:
            schema:
              type: string
              format: binary
          image/png:
            schema:
              type: string
              format: binary
          application/octet-stream:
            schema:
              type: string
              format: binary
          multipart/form-data:
            schema:
              type: object
              properties:
                image:
                  type: string
                  format: binary
              required:
              - image
      x-required-role: read
      security:
      - bearer: []
  /cameras/{camera_id}/undistort-points:
    post:
      tags:
      - points
      summary: Undistort Points Route
      description: 'Distorted pixels to undistorted pixels (of the maps'' camera matrix), normalized,
        or rays.


        A point with no pre-image inside the model''s valid field is null, valid false, counted

        in ``invalid`` and explained in ``message``; ``output: rays`` gives unit rays, also

        those at or beyond 90 degrees a wide-angle lens sees (which no pixel can hold).

        ``covered`` says which input pixels lie in the region the calibration''s corners covered

        and ``field`` how far from the axis they reached.'
      operationId: undistort_points_route_cameras__camera_id__undistort_points_post
      parameters:
      - name: camera_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: camera id
          title: Camera Id
        description: camera id
      - name: version
        in: query
        required: false
        schema:
          anyOf:
          - type: integer
            maximum: 2147483647
            minimum: 1
          - type: 'null'
          description: 'profile version (default: the active one)'
          title: Version
        description: 'profile version (default: the active one)'
      - name: width
        in: query
        required: false
        schema:
          anyOf:
          - type: integer
            maximum: 32767
            minimum: 1
          - type: 'null'
          description: 'default: the profile''s'
          title: Width
        description: 'default: the profile''s'
      - name: height
        in: query
        required: false
        schema:
          anyOf:
          - type: integer
            maximum: 32767
            minimum: 1
          - type: 'null'
          description: 'default: the profile''s'
          title: Height
        description: 'default: the profile''s'
      - name: alpha
        in: query
        required: false
        schema:
          anyOf:
          - type: number
            maximum: 1.0
            minimum: 0.0
          - type: 'null'
          description: 'free scaling; default: keep A'
          title: Alpha
        description: 'free scaling; default: keep A'
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/PointsResponse'
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
        '400':
          description: the body cannot be parsed
          content: *id001
        '408':
          description: the body did not arrive in time
          content: *id001
        '413':
          description: the body is over the route's limit
          content: *id001
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/PointsRequest'
      x-required-role: read
      security:
      - bearer: []
  /cameras/{camera_id}/distort-points:
    post:
      tags:
      - points
      summary: Distort Points Route
      description: 'Undistorted points (pixels of the maps'' camera matrix, or normalized) to distorted

        pixels. Points beyond the model''s valid radius are null, valid false; ``covered`` says

        which output pixels lie in the region the calibration''s corners covered.'
      operationId: distort_points_route_cameras__camera_id__distort_points_post
      parameters:
      - name: camera_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: camera id
          title: Camera Id
        description: camera id
      - name: version
        in: query
        required: false
        schema:
          anyOf:
          - type: integer
            maximum: 2147483647
            minimum: 1
          - type: 'null'
          description: 'profile version (default: the active one)'
          title: Version
        description: 'profile version (default: the active one)'
      - name: width
        in: query
        required: false
        schema:
          anyOf:
          - type: integer
            maximum: 32767
            minimum: 1
          - type: 'null'
          description: 'default: the profile''s'
          title: Width
        description: 'default: the profile''s'
      - name: height
        in: query
        required: false
        schema:
          anyOf:
          - type: integer
            maximum: 32767
            minimum: 1
          - type: 'null'
          description: 'default: the profile''s'
          title: Height
        description: 'default: the profile''s'
      - name: alpha
        in: query
        required: false
        schema:
          anyOf:
          - type: number
            maximum: 1.0
            minimum: 0.0
          - type: 'null'
          description: 'free scaling; default: keep A'
          title: Alpha
        description: 'free scaling; default: keep A'
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/PointsResponse'
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
        '400':
          description: the body cannot be parsed
          content: *id001
        '408':
          description: the body did not arrive in time
          content: *id001
        '413':
          description: the body is over the route's limit
          content: *id001
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/DistortPointsRequest'
      x-required-role: read
      security:
      - bearer: []
  /cameras/{camera_id}/planes:
    post:
      tags:
      - planes
      summary: Create Plane
      description: 'Estimate the plane ``name`` from one view with the active profile fixed, and store
        it.


        The plane''s frame is the target''s own: origin at its object point (0, 0), x and y

        along its axes, in the units of ``square_size`` (mm). Creates the plane (201) or

        replaces the one of that name whole (200, its history restarts). A view that gives

        no pose (too few points, a degenerate view, an RMS above the threshold) is a 422

        naming the reason; nothing is stored then.'
      operationId: create_plane_cameras__camera_id__planes_post
      parameters:
      - name: camera_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: camera id
          title: Camera Id
        description: camera id
      requestBody:
        required: true
        content:
          multipart/form-data:
            schema:
              $ref: '#/components/schemas/Body_create_plane_cameras__camera_id__planes_post'
      responses:
        '201':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/PlanePublic'
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '409':
          description: the camera has as many planes as it may
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '413':
          content: *id001
          description: Request Entity Too Large
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/PlanePublic'
          description: OK
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
        '400':
          description: the body cannot be parsed
          content: *id001
        '408':
          description: the body did not arrive in time
          content: *id001
      x-required-role: write
      security:
      - bearer: []
    get:
      tags:
      - planes
      summary: List Planes
      description: The camera's planes, by name.
      operationId: list_planes_cameras__camera_id__planes_get
      parameters:
      - name: camera_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: camera id
          title: Camera Id
        description: camera id
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                type: array
                items:
                  $ref: '#/components/schemas/PlaneSummary'
                title: Response List Planes Cameras  Camera Id  Planes Get
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
      x-required-role: read
      security:
      - bearer: []
  /cameras/{camera_id}/planes/{name}:
    get:
      tags:
      - planes
      summary: Get Plane
      description: 'One plane: its pose, RMS, uncertainty, the profile version it is of and its history.'
      operationId: get_plane_cameras__camera_id__planes__name__get
      parameters:
      - name: camera_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: camera id
          title: Camera Id
        description: camera id
      - name: name
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: 'plane name: 1-64 of A-Z a-z 0-9 . _ -'
          title: Name
        description: 'plane name: 1-64 of A-Z a-z 0-9 . _ -'
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/PlanePublic'
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
      x-required-role: read
      security:
      - bearer: []
    delete:
      tags:
      - planes
      summary: Delete Plane
      operationId: delete_plane_cameras__camera_id__planes__name__delete
      parameters:
      - name: camera_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: camera id
          title: Camera Id
        description: camera id
      - name: name
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: 'plane name: 1-64 of A-Z a-z 0-9 . _ -'
          title: Name
        description: 'plane name: 1-64 of A-Z a-z 0-9 . _ -'
      responses:
        '204':
          description: Successful Response
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
      x-required-role: admin
      security:
      - bearer: []
  /cameras/{camera_id}/planes/{name}/maps:
    get:
      tags:
      - planes
      summary: Get Plane Maps
      description: 'Metric maps: tables that turn a raw image into a top view of a rectangle of the plane.


        A map over ``UNDISTORT_MAX_MAP_PIXELS`` is refused (413, naming the limit) before

        anything is built.'
      operationId: get_plane_maps_cameras__camera_id__planes__name__maps_get
      parameters:
      - name: camera_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: camera id
          title: Camera Id
        description: camera id
      - name: name
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: 'plane name: 1-64 of A-Z a-z 0-9 . _ -'
          title: Name
        description: 'plane name: 1-64 of A-Z a-z 0-9 . _ -'
      - name: mm_per_pixel
        in: query
        required: true
        schema:
          type: number
          maximum: 1000000.0
          exclusiveMinimum: 0
          description: mm of the plane per pixel
          title: Mm Per Pixel
        description: mm of the plane per pixel
      - name: region
        in: query
        required: true
        schema:
          type: string
          maxLength: 128
          description: 'X0,Y0,X1,Y1: the rectangle of the plane shown, mm (X1 > X0, Y1 > Y0); the output
            is round((X1-X0)/s) by round((Y1-Y0)/s) pixels'
          title: Region
        description: 'X0,Y0,X1,Y1: the rectangle of the plane shown, mm (X1 > X0, Y1 > Y0); the output
          is round((X1-X0)/s) by round((Y1-Y0)/s) pixels'
      - name: map_type
        in: query
        required: false
        schema:
          enum:
          - float32
          - fixed16
          type: string
          default: float32
          title: Map Type
      - name: if-none-match
        in: header
        required: false
        schema:
          anyOf:
          - type: string
          - type: 'null'
          title: If-None-Match
      responses:
        '200':
          description: 'numpy .npz with map1, map2 (for cv2.remap of a raw image), mm_per_pixel and region
            [X0, Y0, X1, Y1]: output pixel (c, r) shows plane point (X0 + c s, Y0 + r s); pixels whose
            ray misses the plane read outside the image'
          content:
            application/octet-stream:
              schema:
                type: string
                format: binary
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '409':
          description: the camera has as many planes as it may
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '413':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Request Entity Too Large
        '304':
          description: not modified (If-None-Match matched the ETag)
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
      x-required-role: read
      security:
      - bearer: []
  /cameras/{camera_id}/planes/{name}/points:
    post:
      tags:
      - planes
      summary: Plane Points
      description: 'Raw pixels to plane points in mm, each with its 1 sigma (and back, ``direction``

        distort).


        A pixel whose ray does not meet the plane in front of the camera is null, valid

        false. The sigma propagates the profile''s parameter covariance and the pose''s

        (``sigma`` false leaves it out; a profile without covariance has none: 422).'
      operationId: plane_points_cameras__camera_id__planes__name__points_post
      parameters:
      - name: camera_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: camera id
          title: Camera Id
        description: camera id
      - name: name
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: 'plane name: 1-64 of A-Z a-z 0-9 . _ -'
          title: Name
        description: 'plane name: 1-64 of A-Z a-z 0-9 . _ -'
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/PlanePointsResponse'
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
        '400':
          description: the body cannot be parsed
          content: *id001
        '408':
          description: the body did not arrive in time
          content: *id001
        '413':
          description: the body is over the route's limit
          content: *id001
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/PlanePointsRequest'
      x-required-role: read
      security:
      - bearer: []
  /cameras/{camera_id}/planes/{name}/image:
    post:
      tags:
      - planes
      summary: Plane Image
      description: 'A raw image of the camera corrected onto a rectangle of the plane (a top view in mm),

        from the plane''s cached metric maps (float32).'
      operationId: plane_image_cameras__camera_id__planes__name__image_post
      parameters:
      - name: camera_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: camera id
          title: Camera Id
        description: camera id
      - name: name
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: 'plane name: 1-64 of A-Z a-z 0-9 . _ -'
          title: Name
        description: 'plane name: 1-64 of A-Z a-z 0-9 . _ -'
      - name: mm_per_pixel
        in: query
        required: true
        schema:
          type: number
          maximum: 1000000.0
          exclusiveMinimum: 0
          description: mm of the plane per pixel
          title: Mm Per Pixel
        description: mm of the plane per pixel
      - name: region
        in: query
        required: true
        schema:
          type: string
          maxLength: 128
          description: 'X0,Y0,X1,Y1: the rectangle of the plane shown, mm (X1 > X0, Y1 > Y0); the output
            is round((X1-X0)/s) by round((Y1-Y0)/s) pixels'
          title: Region
        description: 'X0,Y0,X1,Y1: the rectangle of the plane shown, mm (X1 > X0, Y1 > Y0); the output
          is round((X1-X0)/s) by round((Y1-Y0)/s) pixels'
      - name: interpolation
        in: query
        required: false
        schema:
          enum:
          - nearest
          - linear
          - cubic
          - lanczos4
          - lanczos
          type: string
          default: linear
          title: Interpolation
      - name: format
        in: query
        required: false
        schema:
          anyOf:
          - enum:
            - png
            - jpeg
            type: string
          - type: 'null'
          description: 'default: jpeg for a JPEG, else png'
          title: Format
        description: 'default: jpeg for a JPEG, else png'
      - name: quality
        in: query
        required: false
        schema:
          type: integer
          maximum: 100
          minimum: 1
          description: JPEG quality
          default: 95
          title: Quality
        description: JPEG quality
      responses:
        '200':
          description: 'the raw image corrected onto the plane: pixel (c, r) shows plane point (X0 + c
            s, Y0 + r s)'
          content:
            image/png:
              schema:
                type: string
                format: binary
            image/jpeg:
              schema:
                type: string
                format: binary
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '409':
          description: the camera has as many planes as it may
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
        '413':
          content: *id001
          description: Request Entity Too Large
        '415':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Unsupported Media Type
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
        '400':
          description: the body cannot be parsed
          content: *id001
        '408':
          description: the body did not arrive in time
          content: *id001
      requestBody:
        required: true
        content:
          image/jpeg:
            schema:
              type: string
              format: binary
          image/png:
            schema:
              type: string
              format: binary
          application/octet-stream:
            schema:
              type: string
              format: binary
          multipart/form-data:
            schema:
              type: object
              properties:
                image:
                  type: string
                  format: binary
              required:
              - image
      x-required-role: read
      security:
      - bearer: []
  /cameras/{camera_id}/report:
    get:
      tags:
      - reports
      summary: Get Report
      description: 'The calibration report of the active (or given) version: one HTML page, images inline.'
      operationId: get_report_cameras__camera_id__report_get
      parameters:
      - name: camera_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          description: camera id
          title: Camera Id
        description: camera id
      - name: version
        in: query
        required: false
        schema:
          anyOf:
          - type: integer
            maximum: 2147483647
            minimum: 1
          - type: 'null'
          description: 'profile version (default: the active one)'
          title: Version
        description: 'profile version (default: the active one)'
      - name: if-none-match
        in: header
        required: false
        schema:
          anyOf:
          - type: string
          - type: 'null'
          title: If-None-Match
      responses:
        '200':
          description: HTML
          content:
            text/html:
              schema:
                type: string
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorBody'
          description: Not Found
        '422':
          content: *id001
          description: Unprocessable Entity
        '304':
          description: not modified (If-None-Match matched the ETag)
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
      x-required-role: read
      security:
      - bearer: []
  /healthz:
    get:
      tags:
      - health
      summary: Healthz
      description: The process is up.
      operationId: healthz_healthz_get
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Health'
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '422':
          description: invalid input
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
      x-required-role: none
  /readyz:
    get:
      tags:
      - health
      summary: Readyz
      description: The database answers; ``warnings`` names insecure configuration.
      operationId: readyz_readyz_get
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Ready'
        '503':
          description: Service Unavailable
          content: *id001
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '422':
          description: invalid input
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
      x-required-role: none
  /metrics:
    get:
      tags:
      - health
      summary: Metrics
      description: Prometheus text format.
      operationId: metrics_metrics_get
      responses:
        '200':
          description: Successful Response
          content:
            text/plain:
              schema:
                type: string
        '401':
          description: a bearer token is needed (the route's role has tokens set)
          content: *id001
        '403':
          description: the bearer token does not hold the route's role
          content: *id001
        '405':
          description: the method is not allowed here (the Allow header lists those that are)
          content: *id001
        '422':
          description: invalid input
          content: *id001
        '500':
          description: an unexpected error (the server log has the details)
          content: *id001
        '503':
          description: the database is unavailable
          content: *id001
      x-required-role: none
components:
  schemas:
    ActivateRequest:
      properties:
        version:
          type: integer
          maximum: 2147483647.0
          minimum: 1.0
          title: Version
        force:
          type: boolean
          title: Force
          description: activate a version whose calibration the quality gate rejected
          default: false
      additionalProperties: false
      type: object
      required:
      - version
      title: ActivateRequest
    Body_create_calibration_cameras__camera_id__calibrations_post:
      properties:
        images:
          anyOf:
          - items:
              type: string
              format: binary
              contentMediaType: application/octet-stream
            type: array
          - type: 'null'
          title: Images
          description: images of the target
        points:
          anyOf:
          - type: string
            format: binary
            contentMediaType: application/octet-stream
          - type: 'null'
          title: Points
          description: a points JSON file instead of images
        target:
          anyOf:
          - type: string
            pattern: ^(chessboard|charuco|circles|acircles)$
          - type: 'null'
          title: Target
          description: 'the calibration target: chessboard, charuco, circles, acircles (default chessboard)'
        pattern:
          anyOf:
          - type: string
            maxLength: 16
          - type: 'null'
          title: Pattern
          description: 'COLSxROWS as OpenCV takes it: inner corners of a chessboard (9x6), squares of
            a ChArUco board (11x8), circles of a grid (4x11)'
        square_size:
          anyOf:
          - type: number
            exclusiveMinimum: 0.0
          - type: 'null'
          title: Square Size
          description: square side (chessboard, ChArUco) or circle spacing (grids)
        marker_size:
          anyOf:
          - type: number
            exclusiveMinimum: 0.0
          - type: 'null'
          title: Marker Size
          description: ChArUco marker side (square's units)
        dictionary:
          anyOf:
          - type: string
            maxLength: 32
          - type: 'null'
          title: Dictionary
          description: 'ChArUco dictionary, OpenCV''s name: DICT_5X5_100, ...'
        legacy:
          type: boolean
          title: Legacy
          description: ChArUco board drawn by OpenCV before 4.6 (layout of even row counts)
          default: false
        model:
          type: string
          maxLength: 32
          title: Model
          default: piecewise
        segments:
          type: integer
          maximum: 16.0
          minimum: 1.0
          title: Segments
          default: 2
        inputs_from:
          anyOf:
          - type: string
            pattern: ^[0-9a-f]{32}$
          - type: 'null'
          title: Inputs From
          description: refit the stored inputs of this calibration
        fix:
          anyOf:
          - type: string
            maxLength: 64
          - type: 'null'
          title: Fix
          description: 'parameters to hold, comma-separated: skew, aspect, principal-point (default none:
            skew free)'
        outlier_rejection:
          type: boolean
          title: Outlier Rejection
          description: reject corners beyond k robust sigmas and refit (default on)
          default: true
      type: object
      title: Body_create_calibration_cameras__camera_id__calibrations_post
    Body_create_plane_cameras__camera_id__planes_post:
      properties:
        name:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          title: Name
          description: 1-64 of A-Z a-z 0-9 . _ -
        image:
          anyOf:
          - type: string
            format: binary
            contentMediaType: application/octet-stream
          - type: 'null'
          title: Image
          description: one image of the target lying on the plane
        points:
          anyOf:
          - type: string
            format: binary
            contentMediaType: application/octet-stream
          - type: 'null'
          title: Points
          description: a points JSON file of one view instead
        target:
          anyOf:
          - type: string
            pattern: ^(chessboard|charuco|circles|acircles)$
          - type: 'null'
          title: Target
          description: 'the calibration target: chessboard, charuco, circles, acircles (default chessboard)'
        pattern:
          anyOf:
          - type: string
            maxLength: 16
          - type: 'null'
          title: Pattern
          description: 'COLSxROWS as OpenCV takes it: inner corners of a chessboard (9x6), squares of
            a ChArUco board (11x8), circles of a grid (4x11)'
        square_size:
          anyOf:
          - type: number
            exclusiveMinimum: 0.0
          - type: 'null'
          title: Square Size
          description: square side (chessboard, ChArUco) or circle spacing (grids)
        marker_size:
          anyOf:
          - type: number
            exclusiveMinimum: 0.0
          - type: 'null'
          title: Marker Size
          description: ChArUco marker side (square's units)
        dictionary:
          anyOf:
          - type: string
            maxLength: 32
          - type: 'null'
          title: Dictionary
          description: 'ChArUco dictionary, OpenCV''s name: DICT_5X5_100, ...'
        legacy:
          type: boolean
          title: Legacy
          description: ChArUco board drawn by OpenCV before 4.6 (layout of even row counts)
          default: false
        thickness:
          type: number
          maximum: 1000.0
          minimum: 0.0
          title: Thickness
          description: 'the target''s thickness, mm: the plane is its face moved this far along its normal,
            away from the camera (a board lying on the conveyor)'
          default: 0.0
        max_rms_px:
          anyOf:
          - type: number
            exclusiveMinimum: 0.0
          - type: 'null'
          title: Max Rms Px
          description: 'refuse a view whose RMS under the pose is above this, px (default: the library''s)'
      type: object
      required:
      - name
      title: Body_create_plane_cameras__camera_id__planes_post
    Body_post_verify_cameras__camera_id__verify_post:
      properties:
        images:
          anyOf:
          - items:
              type: string
              format: binary
              contentMediaType: application/octet-stream
            type: array
          - type: 'null'
          title: Images
          description: board images (up to UNDISTORT_VERIFY_MAX_IMAGES)
        points:
          anyOf:
          - items:
              type: string
              format: binary
              contentMediaType: application/octet-stream
            type: array
          - type: 'null'
          title: Points
          description: one points JSON file instead of images
        target:
          anyOf:
          - type: string
            pattern: ^(chessboard|charuco|circles|acircles)$
          - type: 'null'
          title: Target
          description: 'the calibration target: chessboard, charuco, circles, acircles (default chessboard)'
        pattern:
          anyOf:
          - type: string
            maxLength: 16
          - type: 'null'
          title: Pattern
          description: 'COLSxROWS as OpenCV takes it: inner corners of a chessboard (9x6), squares of
            a ChArUco board (11x8), circles of a grid (4x11)'
        square_size:
          anyOf:
          - type: number
            exclusiveMinimum: 0.0
          - type: 'null'
          title: Square Size
          description: square side (chessboard, ChArUco) or circle spacing (grids)
        marker_size:
          anyOf:
          - type: number
            exclusiveMinimum: 0.0
          - type: 'null'
          title: Marker Size
          description: ChArUco marker side (square's units)
        dictionary:
          anyOf:
          - type: string
            maxLength: 32
          - type: 'null'
          title: Dictionary
          description: 'ChArUco dictionary, OpenCV''s name: DICT_5X5_100, ...'
        legacy:
          type: boolean
          title: Legacy
          description: ChArUco board drawn by OpenCV before 4.6 (layout of even row counts)
          default: false
        max_rms_px:
          anyOf:
          - type: number
            exclusiveMinimum: 0.0
          - type: 'null'
          title: Max Rms Px
          description: 'decide by this fixed RMS threshold (px) instead of the model rule (default: the
            server''s UNDISTORT_VERIFY_MAX_RMS_PX, unset: the model rule)'
        alpha:
          type: number
          exclusiveMaximum: 0.5
          exclusiveMinimum: 0.0
          title: Alpha
          description: false-alarm probability of the model rule
          default: 0.001
        version:
          anyOf:
          - type: integer
            maximum: 2147483647.0
            minimum: 1.0
          - type: 'null'
          title: Version
      type: object
      title: Body_post_verify_cameras__camera_id__verify_post
    CalibrationAccepted:
      properties:
        calibration_id:
          type: string
          title: Calibration Id
        status:
          type: string
          enum:
          - queued
          - running
          - succeeded
          - rejected
          - failed
          - cancelled
          title: Status
      type: object
      required:
      - calibration_id
      - status
      title: CalibrationAccepted
    CalibrationPublic:
      properties:
        id:
          type: string
          title: Id
        camera_id:
          type: string
          title: Camera Id
        status:
          type: string
          enum:
          - queued
          - running
          - succeeded
          - rejected
          - failed
          - cancelled
          title: Status
          description: 'queued (waiting for a free worker on any server), running, or final: succeeded,
            rejected (the quality gate failed the fit; see error), failed (see error), cancelled'
        options:
          additionalProperties: true
          type: object
          title: Options
        input_kind:
          type: string
          enum:
          - images
          - points
          title: Input Kind
        inputs:
          type: integer
          title: Inputs
          description: number of uploaded inputs (images or one points file)
        progress:
          $ref: '#/components/schemas/Progress'
        verdict:
          anyOf:
          - additionalProperties: true
            type: object
          - type: 'null'
          title: Verdict
          description: 'the quality gate''s verdict on the chosen fit: status pass/warn/fail and reasons
            (check, level, value, threshold, message); fail ends the job ''rejected'''
        error:
          anyOf:
          - type: string
          - type: 'null'
          title: Error
        profile_version:
          anyOf:
          - type: integer
          - type: 'null'
          title: Profile Version
        attempts:
          type: integer
          title: Attempts
          description: 'starts so far: a job whose server died is taken over, up to UNDISTORT_JOB_MAX_ATTEMPTS'
        created_at:
          type: string
          format: date-time
          title: Created At
        updated_at:
          type: string
          format: date-time
          title: Updated At
        started_at:
          anyOf:
          - type: string
            format: date-time
          - type: 'null'
          title: Started At
          description: when the last attempt started
        detections:
          items:
            $ref: '#/components/schemas/DetectionPublic'
          type: array
          title: Detections
        result:
          anyOf:
          - additionalProperties: true
            type: object
          - type: 'null'
          title: Result
          description: the calibration result (with the model-selection table for all/auto); its per-point
            arrays only with ?arrays=true
      type: object
      required:
      - id
      - camera_id
      - status
      - options
      - input_kind
      - inputs
      - progress
      - error
      - profile_version
      - attempts
      - created_at
      - updated_at
      - detections
      title: CalibrationPublic
      description: One calibration with its result and what was found in each input.
    CalibrationSummary:
      properties:
        id:
          type: string
          title: Id
        camera_id:
          type: string
          title: Camera Id
        status:
          type: string
          enum:
          - queued
          - running
          - succeeded
          - rejected
          - failed
          - cancelled
          title: Status
          description: 'queued (waiting for a free worker on any server), running, or final: succeeded,
            rejected (the quality gate failed the fit; see error), failed (see error), cancelled'
        options:
          additionalProperties: true
          type: object
          title: Options
        input_kind:
          type: string
          enum:
          - images
          - points
          title: Input Kind
        inputs:
          type: integer
          title: Inputs
          description: number of uploaded inputs (images or one points file)
        progress:
          $ref: '#/components/schemas/Progress'
        verdict:
          anyOf:
          - additionalProperties: true
            type: object
          - type: 'null'
          title: Verdict
          description: 'the quality gate''s verdict on the chosen fit: status pass/warn/fail and reasons
            (check, level, value, threshold, message); fail ends the job ''rejected'''
        error:
          anyOf:
          - type: string
          - type: 'null'
          title: Error
        profile_version:
          anyOf:
          - type: integer
          - type: 'null'
          title: Profile Version
        attempts:
          type: integer
          title: Attempts
          description: 'starts so far: a job whose server died is taken over, up to UNDISTORT_JOB_MAX_ATTEMPTS'
        created_at:
          type: string
          format: date-time
          title: Created At
        updated_at:
          type: string
          format: date-time
          title: Updated At
        started_at:
          anyOf:
          - type: string
            format: date-time
          - type: 'null'
          title: Started At
          description: when the last attempt started
      type: object
      required:
      - id
      - camera_id
      - status
      - options
      - input_kind
      - inputs
      - progress
      - error
      - profile_version
      - attempts
      - created_at
      - updated_at
      title: CalibrationSummary
      description: 'A calibration in a list: its state, without the result and the per-image details

        (``GET /calibrations/{cid}`` has those; lists never embed heavy arrays).'
    CameraCreate:
      properties:
        id:
          type: string
          pattern: ^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$
          title: Id
          description: 1-64 of A-Z a-z 0-9 . _ -, the first a letter or digit
        description:
          type: string
          maxLength: 1000
          pattern: ^[^\x00-\x08\x0b\x0c\x0e-\x1f\x7f]*$
          title: Description
          default: ''
      additionalProperties: false
      type: object
      required:
      - id
      title: CameraCreate
    CameraPublic:
      properties:
        id:
          type: string
          title: Id
        description:
          type: string
          title: Description
        created_at:
          type: string
          format: date-time
          title: Created At
        active_version:
          anyOf:
          - type: integer
          - type: 'null'
          title: Active Version
        versions:
          type: integer
          title: Versions
      type: object
      required:
      - id
      - description
      - created_at
      - active_version
      - versions
      title: CameraPublic
    DetectionPublic:
      properties:
        name:
          type: string
          title: Name
        sha256:
          type: string
          title: Sha256
        size:
          type: integer
          title: Size
          description: bytes uploaded
        detected:
          anyOf:
          - type: boolean
          - type: 'null'
          title: Detected
          description: None until the image is processed
        image_size:
          anyOf:
          - items:
              type: integer
            type: array
          - type: 'null'
          title: Image Size
        corners:
          anyOf:
          - type: integer
          - type: 'null'
          title: Corners
          description: number of target points found (corners or circle centres)
        reason:
          anyOf:
          - type: string
          - type: 'null'
          title: Reason
      type: object
      required:
      - name
      - sha256
      - size
      - detected
      title: DetectionPublic
    DiffPublic:
      properties:
        camera_id:
          type: string
          title: Camera Id
        from_version:
          type: integer
          title: From Version
        to_version:
          type: integer
          title: To Version
        size:
          items:
            type: integer
          type: array
          title: Size
        grid:
          items:
            type: integer
          type: array
          title: Grid
        median:
          anyOf:
          - type: number
          - type: 'null'
          title: Median
          description: px, over the image where both are valid
        p95:
          anyOf:
          - type: number
          - type: 'null'
          title: P95
        max:
          anyOf:
          - type: number
          - type: 'null'
          title: Max
        covered:
          anyOf:
          - $ref: '#/components/schemas/DiffStats'
          - type: 'null'
          description: the same over the region both calibrations' data cover
        fit_region:
          type: string
          enum:
          - coverage
          - image
          title: Fit Region
        rotation_deg:
          type: number
          title: Rotation Deg
        pixels:
          items:
            items:
              type: number
            type: array
          type: array
          title: Pixels
        difference:
          items:
            anyOf:
            - type: number
            - type: 'null'
          type: array
          title: Difference
      type: object
      required:
      - camera_id
      - from_version
      - to_version
      - size
      - grid
      - median
      - p95
      - max
      - covered
      - fit_region
      - rotation_deg
      - pixels
      - difference
      title: DiffPublic
      description: The pixel difference of two profile versions after the best-fitting rotation.
    DiffStats:
      properties:
        median:
          anyOf:
          - type: number
          - type: 'null'
          title: Median
        p95:
          anyOf:
          - type: number
          - type: 'null'
          title: P95
        max:
          anyOf:
          - type: number
          - type: 'null'
          title: Max
      type: object
      required:
      - median
      - p95
      - max
      title: DiffStats
    ErrorBody:
      description: 'Every error response: a stable code and a human-readable detail.'
      properties:
        error:
          title: Error
          type: string
        detail:
          title: Detail
          type: string
      required:
      - error
      - detail
      title: ErrorBody
      type: object
    Health:
      properties:
        status:
          type: string
          title: Status
      type: object
      required:
      - status
      title: Health
    ModelErrorPublic:
      properties:
        measured:
          type: boolean
          title: Measured
        method:
          anyOf:
          - type: string
          - type: 'null'
          title: Method
          description: '"candidates"; null when not measured'
        median:
          anyOf:
          - type: number
          - type: 'null'
          title: Median
          description: px
        p95:
          anyOf:
          - type: number
          - type: 'null'
          title: P95
          description: px
        max:
          anyOf:
          - type: number
          - type: 'null'
          title: Max
          description: px
        worst:
          anyOf:
          - type: string
          - type: 'null'
          title: Worst
          description: the candidate of the max
        region:
          anyOf:
          - type: string
          - type: 'null'
          title: Region
          description: '"data region" (or "image" when none is known)'
        candidates:
          additionalProperties:
            type: number
          type: object
          title: Candidates
          description: each candidate's largest difference, px
        text:
          type: string
          title: Text
          description: the figures in words, or "not measured (no candidate fits)"
      type: object
      required:
      - measured
      - method
      - median
      - p95
      - max
      - worst
      - region
      - candidates
      - text
      title: ModelErrorPublic
      description: 'The model''s own error beside the noise-only uncertainty (docs/trust.md).


        How far the other candidate models that fit the same data (a ``model=all``

        calibration''s usable fits) project from the chosen one over the data region,

        after the best-fitting rotation: per pixel the largest difference to any

        candidate, its median, p95 and max. Not measured without candidates (a

        single-model calibration, an imported profile).'
    PlaneChange:
      properties:
        version:
          type: integer
          title: Version
          description: the profile version it was estimated under
        from_version:
          type: integer
          title: From Version
          description: the version the plane was of before
        at:
          type: string
          format: date-time
          title: At
        change:
          anyOf:
          - additionalProperties: true
            type: object
          - type: 'null'
          title: Change
          description: how far the plane moved, mm at its corners (calib.planes.plane_change); null when
            the view gave no pose
        rms_px:
          anyOf:
          - type: number
          - type: 'null'
          title: Rms Px
          description: the view's RMS under the new version, px
        error:
          anyOf:
          - type: string
          - type: 'null'
          title: Error
          description: why the view gave no pose under that version (the pose was kept)
        reason:
          anyOf:
          - type: string
          - type: 'null'
          title: Reason
          description: that error's reason name (too_few_points, ...)
      type: object
      required:
      - version
      - from_version
      - at
      title: PlaneChange
      description: One re-estimation of a plane under another profile version.
    PlanePointsResponse:
      properties:
        points:
          items:
            items:
              anyOf:
              - type: number
              - type: 'null'
            type: array
          type: array
          title: Points
          description: mm (undistort) or raw pixels (distort); null where not valid
        sigma:
          anyOf:
          - items:
              items:
                anyOf:
                - type: number
                - type: 'null'
              type: array
            type: array
          - type: 'null'
          title: Sigma
          description: 1 sigma per coordinate, in the output's units, from the profile's and the pose's
            covariances; null when not asked for
        valid:
          items:
            type: boolean
          type: array
          title: Valid
          description: the ray meets the plane in front of the camera (undistort), or the point projects
            inside the lens model's valid region (distort)
        direction:
          type: string
          enum:
          - undistort
          - distort
          title: Direction
        version:
          type: integer
          title: Version
          description: the profile version of the plane
        plane:
          type: string
          title: Plane
      type: object
      required:
      - points
      - sigma
      - valid
      - direction
      - version
      - plane
      title: PlanePointsResponse
    PlanePublic:
      properties:
        camera_id:
          type: string
          title: Camera Id
        name:
          type: string
          title: Name
        profile_version:
          type: integer
          title: Profile Version
          description: the profile version the pose was estimated with
        current:
          type: boolean
          title: Current
          description: 'the pose is of the camera''s active version (false: its last re-estimation gave
            no pose, see failure)'
        failure:
          anyOf:
          - type: string
          - type: 'null'
          title: Failure
          description: why the view gave no pose under the active version; the pose kept is of profile_version
        thickness:
          type: number
          title: Thickness
          description: mm the plane lies below the target's face
        rms_px:
          type: number
          title: Rms Px
          description: RMS of the view's points under the pose, px
        n_points:
          type: integer
          title: N Points
        ambiguity:
          anyOf:
          - type: string
          - type: 'null'
          title: Ambiguity
          description: why the target's orientation may be ambiguous (a symmetric board), or null
        region:
          items:
            type: number
          type: array
          title: Region
          description: '[X0, Y0, X1, Y1], mm: the rectangle of the plane its target covered'
        created_at:
          type: string
          format: date-time
          title: Created At
        updated_at:
          type: string
          format: date-time
          title: Updated At
        rvec:
          items:
            type: number
          type: array
          title: Rvec
          description: Rodrigues rotation, camera-from-plane
        tvec:
          items:
            type: number
          type: array
          title: Tvec
          description: translation, camera-from-plane, mm
        covariance:
          items:
            items:
              type: number
            type: array
          type: array
          title: Covariance
          description: 6x6 covariance of (rvec, tvec) (rad, mm), from the view's residuals
        image_size:
          items:
            type: integer
          type: array
          title: Image Size
          description: '[width, height] of the view'
        mm_per_pixel:
          anyOf:
          - type: number
          - type: 'null'
          title: Mm Per Pixel
          description: 'mm of the plane per raw pixel at the image centre (null: its ray misses)'
        input_kind:
          type: string
          enum:
          - images
          - points
          title: Input Kind
        target:
          anyOf:
          - additionalProperties: true
            type: object
          - type: 'null'
          title: Target
          description: the target found in the image, if any
        max_rms_px:
          anyOf:
          - type: number
          - type: 'null'
          title: Max Rms Px
          description: 'the RMS threshold asked for (null: default)'
        history:
          items:
            $ref: '#/components/schemas/PlaneChange'
          type: array
          title: History
          description: re-estimations, oldest first
      type: object
      required:
      - camera_id
      - name
      - profile_version
      - current
      - failure
      - thickness
      - rms_px
      - n_points
      - ambiguity
      - region
      - created_at
      - updated_at
      - rvec
      - tvec
      - covariance
      - image_size
      - mm_per_pixel
      - input_kind
      - target
      - max_rms_px
      - history
      title: PlanePublic
      description: 'A measurement plane: its pose (camera-from-plane, mm), uncertainty and history.'
    PlaneSummary:
      properties:
        camera_id:
          type: string
          title: Camera Id
        name:
          type: string
          title: Name
        profile_version:
          type: integer
          title: Profile Version
          description: the profile version the pose was estimated with
        current:
          type: boolean
          title: Current
          description: 'the pose is of the camera''s active version (false: its last re-estimation gave
            no pose, see failure)'
        failure:
          anyOf:
          - type: string
          - type: 'null'
          title: Failure
          description: why the view gave no pose under the active version; the pose kept is of profile_version
        thickness:
          type: number
          title: Thickness
          description: mm the plane lies below the target's face
        rms_px:
          type: number
          title: Rms Px
          description: RMS of the view's points under the pose, px
        n_points:
          type: integer
          title: N Points
        ambiguity:
          anyOf:
          - type: string
          - type: 'null'
          title: Ambiguity
          description: why the target's orientation may be ambiguous (a symmetric board), or null
        region:
          items:
            type: number
          type: array
          title: Region
          description: '[X0, Y0, X1, Y1], mm: the rectangle of the plane its target covered'
        created_at:
          type: string
          format: date-time
          title: Created At
        updated_at:
          type: string
          format: date-time
          title: Updated At
      type: object
      required:
      - camera_id
      - name
      - profile_version
      - current
      - failure
      - thickness
      - rms_px
      - n_points
      - ambiguity
      - region
      - created_at
      - updated_at
      title: PlaneSummary
      description: A measurement plane in a list.
    PointsResponse:
      properties:
        points:
          items:
            items:
              anyOf:
              - type: number
              - type: 'null'
            type: array
          type: array
          title: Points
          description: '[u, v] (or [X, Y, Z] rays), nulls where not valid'
        valid:
          items:
            type: boolean
          type: array
          title: Valid
        invalid:
          type: integer
          title: Invalid
          description: how many points are not valid
          default: 0
        message:
          anyOf:
          - type: string
          - type: 'null'
          title: Message
          description: why points are not valid (beyond the lens's valid field, or rays at or beyond 90
            degrees that only output=rays can give); null when all are
        version:
          type: integer
          title: Version
        camera_matrix:
          anyOf:
          - items:
              items:
                type: number
              type: array
            type: array
          - type: 'null'
          title: Camera Matrix
          description: the camera matrix of the undistorted pixels (as GET maps with the same width, height
            and alpha serves it); null for normalized coordinates
        image_size:
          items:
            type: integer
          type: array
          title: Image Size
          description: '[width, height] of the distorted image'
        covered:
          anyOf:
          - items:
              type: boolean
            type: array
          - type: 'null'
          title: Covered
          description: 'per point: its raw pixel (the input of undistort-points, the output of distort-points)
            is inside the region the calibration''s corners covered, the field the profile is trusted
            over; null when the profile has no coverage (OpenCV/ROS imports)'
        field:
          anyOf:
          - type: string
          - type: 'null'
          title: Field
          description: how far from the axis the calibration's corners reached beside the image corners'
            angle, one line; null when the profile does not say
      type: object
      required:
      - points
      - valid
      - version
      - camera_matrix
      - image_size
      title: PointsResponse
    ProfileVersionPublic:
      properties:
        version:
          type: integer
          title: Version
        active:
          type: boolean
          title: Active
        source:
          type: string
          enum:
          - calibration
          - import
          title: Source
        calibration_id:
          anyOf:
          - type: string
          - type: 'null'
          title: Calibration Id
        sha256:
          type: string
          title: Sha256
        created_at:
          type: string
          format: date-time
          title: Created At
        previous_version:
          anyOf:
          - type: integer
          - type: 'null'
          title: Previous Version
          description: the version that was active when this one was added
        rejected:
          type: boolean
          title: Rejected
          description: 'made by a calibration the quality gate rejected: stored for inspection, activated
            only with force'
          default: false
        warnings:
          items:
            type: string
          type: array
          title: Warnings
          description: what of an imported document was left out, and why (PUT only)
      type: object
      required:
      - version
      - active
      - source
      - calibration_id
      - sha256
      - created_at
      title: ProfileVersionPublic
    Progress:
      properties:
        stage:
          type: string
          title: Stage
        images_done:
          type: integer
          title: Images Done
          description: images processed so far
        images_total:
          type: integer
          title: Images Total
        fraction:
          type: number
          title: Fraction
          description: 0..1 of the whole job
      type: object
      required:
      - stage
      - images_done
      - images_total
      - fraction
      title: Progress
    Ready:
      properties:
        status:
          type: string
          title: Status
        warnings:
          items:
            type: string
          type: array
          title: Warnings
          description: configuration problems (say writes open while reads need a token)
      type: object
      required:
      - status
      title: Ready
    UncertaintyPublic:
      properties:
        camera_id:
          type: string
          title: Camera Id
        version:
          type: integer
          title: Version
        size:
          items:
            type: integer
          type: array
          title: Size
          description: '[width, height]'
        grid:
          items:
            type: integer
          type: array
          title: Grid
          description: '[columns, rows]'
        pixels:
          items:
            items:
              type: number
            type: array
          type: array
          title: Pixels
          description: raw pixels, row by row
        sigma:
          items:
            anyOf:
            - type: number
            - type: 'null'
          type: array
          title: Sigma
          description: '1 sigma worst-direction uncertainty per pixel (px); null: no ray'
        covered:
          items:
            type: boolean
          type: array
          title: Covered
          description: inside the region the calibration data cover
        extrapolated:
          items:
            type: boolean
          type: array
          title: Extrapolated
          description: 'a value outside that region: extrapolated, not measured'
        covers:
          type: string
          title: Covers
          description: what the figure covers and what not (noise only; not the model's own error, a non-flat
            board or a changed camera)
        median_covered:
          anyOf:
          - type: number
          - type: 'null'
          title: Median Covered
        max_covered:
          anyOf:
          - type: number
          - type: 'null'
          title: Max Covered
        median:
          anyOf:
          - type: number
          - type: 'null'
          title: Median
        max:
          anyOf:
          - type: number
          - type: 'null'
          title: Max
        model_error:
          $ref: '#/components/schemas/ModelErrorPublic'
          description: the model's own error, which the noise-only sigma does not include
      type: object
      required:
      - camera_id
      - version
      - size
      - grid
      - pixels
      - sigma
      - covered
      - extrapolated
      - covers
      - median_covered
      - max_covered
      - median
      - max
      - model_error
      title: UncertaintyPublic
      description: Projection uncertainty at infinity over a grid (docs/conventions.md).
    VerificationJobPublic:
      properties:
        id:
          type: string
          title: Id
          description: the job's id, which the stored check keeps
        camera_id:
          type: string
          title: Camera Id
        status:
          type: string
          enum:
          - queued
          - running
          - succeeded
          - rejected
          - failed
          - cancelled
          title: Status
          description: 'queued, running, or final: succeeded (the check is in ''verification'', its verdict
            pass or fail), failed (see error), cancelled'
        profile_version:
          type: integer
          title: Profile Version
          description: the version checked against
        max_rms_px:
          anyOf:
          - type: number
          - type: 'null'
          title: Max Rms Px
          description: 'a fixed threshold; None: the model rule'
        input_kind:
          type: string
          enum:
          - images
          - points
          title: Input Kind
        progress:
          anyOf:
          - $ref: '#/components/schemas/Progress'
          - type: 'null'
          description: the job's; None for a check answered at once
        error:
          anyOf:
          - type: string
          - type: 'null'
          title: Error
        attempts:
          type: integer
          title: Attempts
          description: 'starts so far (0: answered at once)'
        created_at:
          type: string
          format: date-time
          title: Created At
        updated_at:
          type: string
          format: date-time
          title: Updated At
        started_at:
          anyOf:
          - type: string
            format: date-time
          - type: 'null'
          title: Started At
        verification:
          anyOf:
          - $ref: '#/components/schemas/VerificationPublic'
          - type: 'null'
          description: 'the check once stored: the body of a synchronous POST /verify'
      type: object
      required:
      - id
      - camera_id
      - status
      - profile_version
      - max_rms_px
      - input_kind
      - progress
      - error
      - attempts
      - created_at
      - updated_at
      title: VerificationJobPublic
      description: 'A verification and its state: a job while queued or running, then its check.


        ``POST /verify`` answers a small check at once (201, the check itself) and queues

        a larger one (202, this); ``GET /cameras/{id}/verifications/{vid}`` shows either.'
    VerificationPublic:
      properties:
        id:
          type: string
          title: Id
        camera_id:
          type: string
          title: Camera Id
        profile_version:
          type: integer
          title: Profile Version
        verdict:
          type: string
          enum:
          - pass
          - fail
          - inconclusive
          title: Verdict
          description: 'pass, fail, or inconclusive (model rule: too few or too weak views to tell)'
        rule:
          type: string
          enum:
          - model
          - max_rms
          title: Rule
          description: 'the decision rule: ''model'' compares with what the profile''s calibration predicts
            (noise level and parameter uncertainty, see drift); ''max_rms'' a fixed RMS threshold (every
            check stored before the model rule)'
        reason:
          type: string
          title: Reason
          description: the verdict in words
        rms:
          type: number
          title: Rms
          description: RMS over all corners, px
        rms_inliers:
          anyOf:
          - type: number
          - type: 'null'
          title: Rms Inliers
          description: RMS over the corners the calibration's outlier rule kept, px
        set_aside:
          type: integer
          title: Set Aside
          description: corners set aside by that rule
          default: 0
        max_rms_px:
          anyOf:
          - type: number
          - type: 'null'
          title: Max Rms Px
          description: 'the max_rms rule''s threshold; None: model'
        drift:
          anyOf:
          - additionalProperties: true
            type: object
          - type: 'null'
          title: Drift
          description: 'the model rule''s statistics: statistic (T/dof, 1 on average for an unchanged
            camera), dof, calibration_dof, p_value, alpha, coverage (share of the calibration''s data
            region the corners cover), verdict, reason, change_px {median, max, sigma_at_max, at} (the
            estimated change of the projection over the data region after the best-fitting rotation, px)
            and regions [{region, points, rms, ratio, disagrees}] (the residuals by third of the image);
            None for checks stored before it or profiles without covariance'
        input_kind:
          type: string
          enum:
          - images
          - points
          title: Input Kind
        worst:
          additionalProperties: true
          type: object
          title: Worst
          description: '{view, index, px} of the worst corner'
        per_view_rms:
          additionalProperties:
            type: number
          type: object
          title: Per View Rms
        views:
          items:
            additionalProperties: true
            type: object
          type: array
          title: Views
        created_at:
          type: string
          format: date-time
          title: Created At
      type: object
      required:
      - id
      - camera_id
      - profile_version
      - verdict
      - rule
      - reason
      - rms
      - max_rms_px
      - input_kind
      - worst
      - per_view_rms
      - views
      - created_at
      title: VerificationPublic
      description: 'A stored drift check: poses fitted with the profile fixed.'
    PointsRequest:
      additionalProperties: false
      properties:
        points:
          items:
            items:
              type: number
            maxItems: 2
            minItems: 2
            type: array
          maxItems: 500000
          title: Points
          type: array
        output:
          default: pixels
          description: undistorted pixels of the new camera matrix, normalized coordinates, or unit camera-frame
            rays [X, Y, Z] (every ray the lens sees, also at or beyond 90 degrees from the axis, which
            wide-angle lenses reach and no pixel can hold)
          enum:
          - pixels
          - normalized
          - rays
          title: Output
          type: string
        camera_matrix:
          anyOf:
          - description: an explicit new camera matrix (3x3, rows) for the undistorted pixels, instead
              of the alpha query parameter
            items:
              items:
                type: number
              maxItems: 3
              minItems: 3
              type: array
            maxItems: 3
            minItems: 3
            type: array
          - type: 'null'
          default: null
          title: Camera Matrix
      required:
      - points
      title: PointsRequest
      type: object
    DistortPointsRequest:
      additionalProperties: false
      properties:
        points:
          items:
            items:
              type: number
            maxItems: 2
            minItems: 2
            type: array
          maxItems: 500000
          title: Points
          type: array
        input:
          default: pixels
          description: undistorted points in pixels of the new camera matrix, or normalized
          enum:
          - pixels
          - normalized
          title: Input
          type: string
        camera_matrix:
          anyOf:
          - description: an explicit new camera matrix (3x3, rows) for the undistorted pixels, instead
              of the alpha query parameter
            items:
              items:
                type: number
              maxItems: 3
              minItems: 3
              type: array
            maxItems: 3
            minItems: 3
            type: array
          - type: 'null'
          default: null
          title: Camera Matrix
      required:
      - points
      title: DistortPointsRequest
      type: object
    PlanePointsRequest:
      additionalProperties: false
      properties:
        points:
          items:
            items:
              type: number
            maxItems: 2
            minItems: 2
            type: array
          maxItems: 500000
          title: Points
          type: array
        direction:
          default: undistort
          description: 'undistort: raw pixels (u, v) to plane points (X, Y) in mm; distort: plane points
            in mm to raw pixels'
          enum:
          - undistort
          - distort
          title: Direction
          type: string
        sigma:
          default: true
          description: give each point's 1 sigma uncertainty (needs a profile with a covariance)
          title: Sigma
          type: boolean
      required:
      - points
      title: PlanePointsRequest
      type: object
  securitySchemes:
    bearer:
      type: http
      scheme: bearer
      description: 'a token of UNDISTORT_READ_TOKENS, UNDISTORT_WRITE_TOKENS (UNDISTORT_API_TOKENS) or
        UNDISTORT_ADMIN_TOKENS; a role''s routes are open while it has no tokens. Roles: read, write,
        admin.'
