"""Conditional GETs: one ETag rule for maps, reports and profiles."""

from __future__ import annotations

from fastapi.testclient import TestClient

from service.api.etags import etag_matches


def test_weak_star_and_lists_match() -> None:
    assert etag_matches('"a"', '"a"')
    assert etag_matches('W/"a"', '"a"')
    assert etag_matches('"b", W/"a"', '"a"')
    assert etag_matches("*", '"a"')
    assert not etag_matches('"b"', '"a"')
    assert not etag_matches(None, '"a"')
    assert not etag_matches("", '"a"')


def test_profile_answers_304_per_format(client: TestClient, camera: str) -> None:
    url = f"/cameras/{camera}/profile"
    tags = {}
    for fmt in ("json", "opencv-yaml", "ros-yaml"):
        r = client.get(url, params={"format": fmt})
        assert r.status_code == 200
        tags[fmt] = r.headers["etag"]
        again = client.get(url, params={"format": fmt}, headers={"If-None-Match": tags[fmt]})
        assert again.status_code == 304 and again.content == b""
        assert again.headers["etag"] == tags[fmt]
        assert again.headers["x-profile-version"] == r.headers["x-profile-version"]
    assert len(set(tags.values())) == 3  # each representation has its own tag
    # another format's tag is another representation: the body is sent
    r = client.get(url, params={"format": "ros-yaml"}, headers={"If-None-Match": tags["json"]})
    assert r.status_code == 200 and r.content


def test_report_honours_weak_tags(client: TestClient, camera: str) -> None:
    url = f"/cameras/{camera}/report"
    etag = client.get(url).headers["etag"]
    assert client.get(url, headers={"If-None-Match": f"W/{etag}"}).status_code == 304
    assert client.get(url, headers={"If-None-Match": "*"}).status_code == 304
