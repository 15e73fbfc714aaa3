// The OpenGL 3.3 core entry points the renderer uses, loaded from the current context's
// GetProcAddress (OSMesa and EGL each bring their own GL; nothing links libGL).
#pragma once

#include <GL/glcorearb.h>

#include <stdexcept>
#include <string>

#include "cpp/render/gl_context.h"

namespace hiroc::render {

#define HIROC_GL_FUNCTIONS(X)                                                               \
  X(PFNGLGETERRORPROC, GetError)                           \
  X(PFNGLENABLEPROC, Enable)                           \
  X(PFNGLVIEWPORTPROC, Viewport)  \
  X(PFNGLCLEARBUFFERFVPROC, ClearBufferfv) X(PFNGLCLEARBUFFERIVPROC, ClearBufferiv)         \
  X(PFNGLDRAWELEMENTSPROC, DrawElements) X(PFNGLREADPIXELSPROC, ReadPixels)                     \
  X(PFNGLPIXELSTOREIPROC, PixelStorei)                           \
  X(PFNGLGENBUFFERSPROC, GenBuffers) X(PFNGLDELETEBUFFERSPROC, DeleteBuffers)               \
  X(PFNGLBINDBUFFERPROC, BindBuffer) X(PFNGLBUFFERDATAPROC, BufferData)                     \
  X(PFNGLBUFFERSUBDATAPROC, BufferSubData) X(PFNGLGENVERTEXARRAYSPROC, GenVertexArrays)     \
  X(PFNGLDELETEVERTEXARRAYSPROC, DeleteVertexArrays)                                        \
  X(PFNGLBINDVERTEXARRAYPROC, BindVertexArray)                                              \
  X(PFNGLENABLEVERTEXATTRIBARRAYPROC, EnableVertexAttribArray)                              \
  X(PFNGLVERTEXATTRIBPOINTERPROC, VertexAttribPointer)                                      \
  X(PFNGLVERTEXATTRIBIPOINTERPROC, VertexAttribIPointer)                                    \
  X(PFNGLCREATESHADERPROC, CreateShader) X(PFNGLSHADERSOURCEPROC, ShaderSource)             \
  X(PFNGLCOMPILESHADERPROC, CompileShader) X(PFNGLGETSHADERIVPROC, GetShaderiv)             \
  X(PFNGLGETSHADERINFOLOGPROC, GetShaderInfoLog) X(PFNGLDELETESHADERPROC, DeleteShader)     \
  X(PFNGLCREATEPROGRAMPROC, CreateProgram) X(PFNGLATTACHSHADERPROC, AttachShader)           \
  X(PFNGLLINKPROGRAMPROC, LinkProgram) X(PFNGLGETPROGRAMIVPROC, GetProgramiv)               \
  X(PFNGLGETPROGRAMINFOLOGPROC, GetProgramInfoLog) X(PFNGLDELETEPROGRAMPROC, DeleteProgram) \
  X(PFNGLUSEPROGRAMPROC, UseProgram) X(PFNGLGETUNIFORMLOCATIONPROC, GetUniformLocation)     \
  X(PFNGLUNIFORM1IPROC, Uniform1i) X(PFNGLUNIFORM3IPROC, Uniform3i)                         \
  X(PFNGLUNIFORM3FVPROC, Uniform3fv) X(PFNGLUNIFORMMATRIX4FVPROC, UniformMatrix4fv)         \
  X(PFNGLGENTEXTURESPROC, GenTextures) X(PFNGLDELETETEXTURESPROC, DeleteTextures)           \
  X(PFNGLBINDTEXTUREPROC, BindTexture) X(PFNGLTEXBUFFERPROC, TexBuffer)                     \
  X(PFNGLACTIVETEXTUREPROC, ActiveTexture) X(PFNGLGENFRAMEBUFFERSPROC, GenFramebuffers)     \
  X(PFNGLDELETEFRAMEBUFFERSPROC, DeleteFramebuffers)                                        \
  X(PFNGLBINDFRAMEBUFFERPROC, BindFramebuffer)                                              \
  X(PFNGLFRAMEBUFFERRENDERBUFFERPROC, FramebufferRenderbuffer)                              \
  X(PFNGLCHECKFRAMEBUFFERSTATUSPROC, CheckFramebufferStatus)                                \
  X(PFNGLGENRENDERBUFFERSPROC, GenRenderbuffers)                                            \
  X(PFNGLDELETERENDERBUFFERSPROC, DeleteRenderbuffers)                                      \
  X(PFNGLBINDRENDERBUFFERPROC, BindRenderbuffer)                                            \
  X(PFNGLRENDERBUFFERSTORAGEPROC, RenderbufferStorage) X(PFNGLDRAWBUFFERSPROC, DrawBuffers) \
  X(PFNGLREADBUFFERPROC, ReadBuffer) X(PFNGLTEXIMAGE3DPROC, TexImage3D)                      \
  X(PFNGLTEXPARAMETERIPROC, TexParameteri) X(PFNGLGENERATEMIPMAPPROC, GenerateMipmap)     \
  X(PFNGLFRAMEBUFFERTEXTUREPROC, FramebufferTexture)                                        \
  X(PFNGLFRAMEBUFFERTEXTURELAYERPROC, FramebufferTextureLayer)

struct GlApi {
#define HIROC_GL_MEMBER(type, name) type name = nullptr;
  HIROC_GL_FUNCTIONS(HIROC_GL_MEMBER)
#undef HIROC_GL_MEMBER

  explicit GlApi(const GlContext& ctx) {
#define HIROC_GL_LOAD(type, name)                                                          \
  name = reinterpret_cast<type>(ctx.GetProcAddress("gl" #name));                           \
  if (!name) throw std::runtime_error("the OpenGL context lacks gl" #name " (need GL 3.3)");
    HIROC_GL_FUNCTIONS(HIROC_GL_LOAD)
#undef HIROC_GL_LOAD
  }
};

}  // namespace hiroc::render
